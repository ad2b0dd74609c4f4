"""The browser editor: viser widgets and gizmos wired to an :class:`EditorState`.

The scene shows every existing handle as a coloured mesh (canonical frame, +Y up). Click a
handle (or pick it in the "Handle" list) to select it: a cuboid or superquadric gets a
move/rotate gizmo and half-extent sliders (a superquadric also its two exponents), a
sphere-triangle one move gizmo per sphere and radius sliders. With a VAE checkpoint, "Adapt rest of shape" re-fits the whole set to the
edits (paper Eq. 7) and "Sample" / "Complete from selected" call the other latent-space
applications.
"""

from __future__ import annotations

import contextlib
import io
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from shapehandles.editor.actions import ModelActions
from shapehandles.editor.state import (
    BOX_LAYOUT_TYPES,
    EXPONENT_RANGE,
    MIN_SIZE,
    EditorState,
    cuboid_pose,
    sphere_centres,
)
from shapehandles.errors import ShapeHandlesError
from shapehandles.viz.colors import handle_colors
from shapehandles.viz.export import handle_meshes

NONE = "none"
SELECTED_COLOR = (20, 20, 20)


class Editor:
    """One editor session: a viser server showing and editing ``state``'s handle set."""

    def __init__(
        self, state: EditorState, server, actions: ModelActions | None = None, title: str = "", plain_lighting: bool = False
    ) -> None:
        self.state = state
        self.server = server
        self.actions = actions
        self._meshes: dict[int, object] = {}
        self._gizmos: list = []
        self._selection_folder = None
        self._overlay = None
        self._worker = ThreadPoolExecutor(max_workers=1)  # model calls, one at a time, off the event loop
        self._busy = threading.Lock()
        self._build_scene(plain_lighting)
        self._build_gui(title)
        self.redraw()

    # --- scene ---------------------------------------------------------------------------

    def _build_scene(self, plain_lighting: bool) -> None:
        scene = self.server.scene
        scene.set_up_direction("+y")
        if plain_lighting:  # no environment map (prefiltering it in software WebGL blocks the page ~10 s)
            scene.configure_environment_map(None)
            scene.configure_default_lights(cast_shadow=False)
            scene.add_light_hemisphere("/light", sky_color=(255, 255, 255), ground_color=(90, 90, 90), intensity=1.2)
        scene.add_grid("/grid", width=2.0, height=2.0, plane="xz", cell_size=0.1, section_size=0.5, position=(0, -1, 0))
        self.server.initial_camera.position = (1.8, 1.2, 2.4)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.initial_camera.up = (0.0, 1.0, 0.0)

    def _colors(self) -> np.ndarray:
        return handle_colors(len(self.state.handles))[:, :3]

    def _draw_handle(self, index: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        color = tuple(int(c) for c in self._colors()[index])
        mesh = self.server.scene.add_mesh_simple(
            f"/handles/{index}", vertices.astype(np.float32), faces.astype(np.uint32), color=color, flat_shading=True
        )
        mesh.on_click(lambda _event, i=index: self._select(i))
        self._meshes[index] = mesh
        if index == self.state.selected:
            self._overlay = self.server.scene.add_mesh_simple(
                "/selection", vertices.astype(np.float32), faces.astype(np.uint32), color=SELECTED_COLOR, wireframe=True, opacity=0.35
            )

    def _redraw_one(self, index: int) -> None:
        ht = self.state.handles.handle_type
        self._draw_handle(index, *ht.mesh(self.state.handles.params[index]))

    def redraw(self) -> None:
        """Rebuild every mesh, the selection's gizmos and widgets, and the buttons' states."""
        with self.state.lock:
            parts = handle_meshes(self.state.handles)
            with self.server.atomic():
                for i in set(self._meshes) - {i for _, _, i in parts}:
                    self._meshes.pop(i).remove()
                if self._overlay is not None:
                    self._overlay.remove()
                    self._overlay = None
                for v, f, i in parts:
                    self._draw_handle(i, v, f)
            self._rebuild_selection()
            options = [NONE] + [str(i) for i in self.state.existing()]
            self._dropdown.options = options
            self._dropdown.value = NONE if self.state.selected is None else str(self.state.selected)
            self._undo_button.disabled = not self.state.can_undo
            self._header.content = (
                f"**{self._title}**: {len(self.state.existing())} {self.state.handles.type} handles.  \n"
                "Click a handle to select it; drag its gizmo; set sizes with the sliders."
            )

    # --- selection: gizmos and sliders ---------------------------------------------------

    def _select(self, index: int | None) -> None:
        if index == self.state.selected:
            return
        self.state.select(index)
        self.state.end_gesture()
        self.redraw()

    def _rebuild_selection(self) -> None:
        for g in self._gizmos:
            g.remove()
        self._gizmos = []
        if self._selection_folder is not None:
            self._selection_folder.remove()
            self._selection_folder = None
        i = self.state.selected
        if i is None:
            return
        p = self.state.handles.params[i]
        gui, scene = self.server.gui, self.server.scene
        self._selection_folder = gui.add_folder(f"Handle {i}", order=20)
        with self._selection_folder:
            if self.state.handles.type in BOX_LAYOUT_TYPES:
                position, wxyz = cuboid_pose(p)
                g = scene.add_transform_controls(
                    "/gizmo/pose", scale=_gizmo_scale(p[3:6]), position=position, wxyz=wxyz, depth_test=False
                )
                g.on_update(self._on_gizmo(lambda pos, q: self.state.set_pose(i, pos, q)))
                self._gizmos.append(g)
                for axis, name in enumerate("xyz"):
                    s = gui.add_slider(f"half-extent {name}", MIN_SIZE, max(1.0, 2 * p[3 + axis]), 0.005, float(p[3 + axis]))
                    s.on_update(self._on_slider(lambda v, axis=axis: self._set_half_extent(i, axis, v)))
                if self.state.handles.type == "superquadric":
                    for k, name in enumerate(("e1 (along z)", "e2 (in xy)")):
                        s = gui.add_slider(f"shape {name}", *EXPONENT_RANGE, 0.01, float(p[12 + k]))
                        s.on_update(self._on_slider(lambda v, k=k: self.state.set_exponent(i, k, v)))
            else:
                for k, c in enumerate(sphere_centres(p)):
                    g = scene.add_transform_controls(
                        f"/gizmo/sphere{k}", scale=0.2, position=c, disable_rotations=True, depth_test=False
                    )
                    g.on_update(self._on_gizmo(lambda pos, _q, k=k: self.state.set_centre(i, k, pos)))
                    self._gizmos.append(g)
                for k in range(3):
                    s = gui.add_slider(f"radius {k + 1}", MIN_SIZE, max(0.5, 2 * p[k]), 0.0025, float(p[k]))
                    s.on_update(self._on_slider(lambda v, k=k: self.state.set_radius(i, k, v)))
            remove = gui.add_button("Remove handle", color="red", icon="trash")
            remove.on_click(lambda _e: self._do(lambda: self.state.remove(i)))

    def _on_gizmo(self, apply: Callable[[np.ndarray, np.ndarray], None]):
        async def callback(event) -> None:  # async keeps start/update/end in order
            if event.phase == "start":
                self.state.end_gesture()
                return
            with self.state.lock:
                if self.state.selected is None:  # a late event from a gizmo that is gone
                    return
                apply(np.asarray(event.target.position), np.asarray(event.target.wxyz))
                self._refresh_selected()
            if event.phase == "end":
                self.state.end_gesture()
                self._undo_button.disabled = not self.state.can_undo
                if self.actions is not None and self._live.value:
                    self._submit(self.adapt)

        return callback

    def _refresh_selected(self) -> None:
        i = self.state.selected
        if self._overlay is not None:
            self._overlay.remove()
            self._overlay = None
        self._redraw_one(i)

    def _on_slider(self, apply: Callable[[float], None]):
        async def callback(event) -> None:  # async: a drag's values arrive in order
            if event.client is None:  # our own assignment, not the user's
                return
            with self.state.lock:
                apply(float(event.target.value))
                self._refresh_selected()
            self._undo_button.disabled = False

        return callback

    def _set_half_extent(self, index: int, axis: int, value: float) -> None:
        l = self.state.handles.params[index, 3:6].copy()
        l[axis] = value
        self.state.set_half_extents(index, l)

    # --- panel ---------------------------------------------------------------------------

    def _build_gui(self, title: str) -> None:
        gui = self.server.gui
        self._title = title or "handles"
        self._header = gui.add_markdown("", order=0)
        self._dropdown = gui.add_dropdown("Handle", [NONE], initial_value=NONE, order=1)

        @self._dropdown.on_update
        def _(event) -> None:
            if event.client is None:
                return
            v = event.target.value
            self._select(None if v == NONE else int(v))

        self._undo_button = gui.add_button("Undo", icon="arrow-back-up", disabled=True, order=2)
        self._undo_button.on_click(lambda _e: self._do(self.state.undo))
        self._save_button = gui.add_button("Save", icon="device-floppy", order=3)
        self._save_button.on_click(lambda _e: self.save())
        self._status = gui.add_markdown(f"Save writes `{self.state.output.name}`.", order=4)
        if self.actions is not None:
            with gui.add_folder("Model", order=10):
                self._edit_gamma = gui.add_number(
                    "edit gamma", self.actions.edit_gamma, min=0.0, step=0.01, hint="weight of ||z - z_A|| (Eq. 7)"
                )
                adapt = gui.add_button("Adapt rest of shape", icon="wand")
                adapt.on_click(lambda _e: self._submit(self.adapt))
                self._live = gui.add_checkbox("Adapt on release", False)
                sample = gui.add_button("Sample", icon="dice")
                sample.on_click(lambda _e: self._submit(self.sample))
                self._complete_gamma = gui.add_number(
                    "complete gamma", self.actions.complete_gamma, min=0.0, step=0.01, hint="weight of sum e_i (Eq. 6)"
                )
                complete = gui.add_button("Complete from selected", icon="puzzle")
                complete.on_click(lambda _e: self._submit(self.complete))
                self._seed = 0

    @property
    def status(self) -> str:
        """The panel's status line (last save, model result or error)."""
        return self._status.content

    def _say(self, text: str) -> None:
        self._status.content = text

    def _do(self, action: Callable[[], object]) -> None:
        try:
            action()
        except ShapeHandlesError as e:
            self._say(f"**error:** {e}")
        self.redraw()

    def save(self) -> None:
        """Write the current set to the output file (the Save button)."""
        try:
            path = self.state.save()
        except ShapeHandlesError as e:
            self._say(f"**error:** {e}")
            return
        self._say(f"Saved `{path.name}`.")

    # --- model actions (the buttons run them one at a time on the worker thread) ----------

    def _submit(self, job: Callable[[], None]) -> None:
        if not self._busy.acquire(blocking=False):
            self._say("The model is still busy; try again when it finishes.")
            return

        def run() -> None:
            try:
                job()
            except ShapeHandlesError as e:
                self._say(f"**error:** {e}")
            except Exception as e:  # noqa: BLE001 - a failed model call must not kill the editor
                self._say(f"**error:** {type(e).__name__}: {e}")
            finally:
                self._busy.release()

        self._worker.submit(run)

    def adapt(self) -> None:
        """Re-fit the whole set to the edits from the base set (Eq. 7) and adopt the result."""
        self._say("Adapting the rest of the shape...")
        with self.state.lock:
            base, edited = self.state.base, self.state.snapshot()
        result = self.actions.adapt(base, edited, gamma=float(self._edit_gamma.value))
        self.state.replace(result)
        self.redraw()
        m = result.meta
        self._say(
            f"Adapted: coverage {m.get('coverage', float('nan')):.4g} (was {m.get('coverage_start', float('nan')):.4g}), "
            f"{m.get('existing', '?')} handles. Undo restores your edit."
        )

    def sample(self) -> None:
        """Replace the set by a new sample of the model (the next seed)."""
        self._say("Sampling...")
        self._seed += 1
        self.state.replace(self.actions.sample(seed=self._seed))
        self.redraw()
        self._say(f"Sampled a new shape (seed {self._seed}).")

    def complete(self) -> None:
        """Replace the set by the model's completion of the selected handle alone (Eq. 6)."""
        with self.state.lock:
            i = self.state.selected
            if i is None:
                raise ShapeHandlesError("select a handle to complete from")
            partial = self.state.snapshot()
            keep = np.zeros(len(partial), dtype=bool)
            keep[i] = True
            partial.params, partial.existence = partial.params[keep], partial.existence[keep]
        self._say("Completing from the selected handle...")
        result = self.actions.complete(partial, gamma=float(self._complete_gamma.value))
        self.state.replace(result)
        self.redraw()
        self._say(f"Completed from handle {i}: {result.meta.get('existing', '?')} handles.")

    def close(self) -> None:
        self._worker.shutdown(wait=False, cancel_futures=True)
        self.server.stop()


def _gizmo_scale(half_extents: np.ndarray) -> float:
    return float(np.clip(1.5 * np.max(half_extents), 0.15, 0.6))


def start_editor(
    handles_path: Path,
    output: Path,
    checkpoint: Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    plain_lighting: bool = False,
) -> Editor:
    """Load the handle file (and checkpoint), start the server and return the running editor."""
    import viser

    from shapehandles.handle_file import load_handles

    state = EditorState(load_handles(handles_path), output)
    actions = ModelActions.load(checkpoint, state.handles.type) if checkpoint is not None else None
    with contextlib.redirect_stdout(io.StringIO()):  # viser's banner; the CLI prints the address itself
        server = viser.ViserServer(host=host, port=port, label="shapehandles editor", verbose=False)
    return Editor(state, server, actions, title=Path(handles_path).name, plain_lighting=plain_lighting)

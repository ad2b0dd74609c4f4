import json

import numpy as np
import pytest
from conftest import assert_clean_failure, run_cli

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet, load_handles, save_handles

BOX = [0, 0, 0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0]


def test_round_trip(tmp_path):
    hs = HandleSet("cuboid", np.array([BOX, BOX]), np.array([1.0, 0.25]), Frame(np.array([1.0, 2, 3]), 2.5), {"id": "x"})
    p = save_handles(hs, tmp_path / "a.json")
    back = load_handles(p)
    assert back.type == "cuboid" and np.array_equal(back.params, hs.params)
    assert np.array_equal(back.existence, hs.existence) and back.meta == {"id": "x"}
    assert np.array_equal(back.frame.center, [1, 2, 3]) and back.frame.scale == 2.5
    assert len(back.existing()) == 1
    assert np.allclose(back.frame.to_canonical(back.frame.to_source(np.ones(3))), 1)


BAD = {
    "wrong type": ({"format": "shapehandles/1", "type": "blob", "params": [BOX]}, "unknown handle type"),
    "wrong length": ({"format": "shapehandles/1", "type": "cuboid", "params": [BOX[:11]]}, "11 parameters"),
    "negative size": ({"format": "shapehandles/1", "type": "cuboid", "params": [BOX[:3] + [-1, 1, 1] + BOX[6:]]}, "negative size"),
    "nan": ('{"format": "shapehandles/1", "type": "cuboid", "params": [[NaN,0,0,1,1,1,1,0,0,0,1,0]]}', "nan"),
    "negative radius": ({"format": "shapehandles/1", "type": "sphere_triangle", "params": [[-0.1] + [0] * 11]}, "negative radius"),
    "no format": ({"type": "cuboid", "params": [BOX]}, "format"),
    "bad existence": ({"format": "shapehandles/1", "type": "cuboid", "params": [BOX], "existence": [2]}, "existence"),
    "degenerate rotation": ({"format": "shapehandles/1", "type": "cuboid", "params": [BOX[:6] + [1, 0, 0, 2, 0, 0]]}, "degenerate rotation"),
    "not json": ("{not json", "not valid json"),
    "empty": ("", "empty"),
    "a list": ("[1, 2]", "JSON object"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_malformed_files_are_rejected(tmp_path, name):
    content, needle = BAD[name]
    p = tmp_path / "bad.json"
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(ShapeHandlesError, match="(?i)" + needle):
        load_handles(p)


def test_cli_rejects_malformed_file_with_one_line(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(BAD["negative size"][0]))
    assert_clean_failure(run_cli("info", p), "negative size", "bad.json")
    assert_clean_failure(run_cli("export", tmp_path / "missing.json", "-o", tmp_path / "x.glb"), "not found")
    assert not (tmp_path / "x.glb").exists()


def test_cli_export_and_info(tmp_path):
    import trimesh

    hs = HandleSet("cuboid", np.array([BOX, [0.5, 0, 0, 0.1, 0.1, 0.1, 1, 1, 0, 0, 1, 1]]))
    src = save_handles(hs, tmp_path / "h.json")
    for ext in ("glb", "obj", "ply"):
        out = tmp_path / f"h.{ext}"
        proc = run_cli("export", src, "-o", out)
        assert proc.returncode == 0, proc.stderr
        m = trimesh.load(out, force="mesh")
        assert len(m.faces) == 24
    proc = run_cli("info", src, "--json-output")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["existing"] == 2 and abs(info["sum_volume"] - (0.1 + 0.008)) < 1e-9
    assert 0.09 < info["union_volume"] < 0.108 + 0.01
    bad = run_cli("export", src, "-o", tmp_path / "h.xyz")
    assert_clean_failure(bad, "h.xyz")


def test_numpy_rotations_and_meshes_equal_the_torch_kernels():
    """The meshes (export, render) rotate with the kernel run on numpy: same as on tensors, fallbacks included."""
    import torch

    from shapehandles.handles import CUBOID, SUPERQUADRIC
    from shapehandles.kernels import cuboid, superquadric
    from shapehandles.kernels.rotation import rotation_6d_to_matrix

    rng = np.random.default_rng(0)
    p = np.concatenate([rng.normal(size=(40, 3)), rng.uniform(0.1, 1, (40, 3)), rng.normal(size=(40, 6))], 1)
    p[0, 6:9] = 0  # zero r1: the x axis
    p[1, 9:12] = 3 * p[1, 6:9]  # r2 parallel to r1
    p[2, 6:12] = 0
    p[3, 6:9], p[3, 9:12] = [0.95, 0.1, 0], [1.9, 0.2, 0]  # parallel, b1 close to x: the y-axis fallback
    t = torch.as_tensor(p)
    expected = rotation_6d_to_matrix(t[:, 6:9], t[:, 9:12]).numpy()
    assert np.allclose(rotation_6d_to_matrix(p[:, 6:9], p[:, 9:12]), expected, rtol=0, atol=1e-14)
    for row in p:
        assert np.allclose(CUBOID.mesh(row)[0], cuboid.corners(torch.as_tensor(row)).numpy(), rtol=0, atol=1e-14)
        sq = np.concatenate([row, [0.5, 1.5]])
        v, _ = SUPERQUADRIC.mesh(sq)  # on the kernel's surface F = 1, so rotated as the kernel rotates
        f = superquadric.inside_outside(torch.as_tensor(v), torch.as_tensor(sq)).numpy()
        assert np.allclose(f, 1.0, rtol=0, atol=1e-9)

"""The one-command demo (``shapehandles demo``): data -> training -> evaluation -> applications -> pictures.

On the embedded procedural shapes (or a real source with ``--source psb``) it prepares cuboid
supervision from the parts and sphere-meshes from the meshes, trains a cuboid VAE and a cuboid
parser with the paper's alternating schedule shortened to fit a 2-core CPU (side by side, half
the cores each: :mod:`.background`), scores the parser on held-out shapes (:mod:`.evaluation`),
parses held-out real meshes with the shipped parsers (:mod:`.shipped`), and draws the paper's
figures from the trained models (:mod:`.figures`). Everything lands in one
folder; the last lines say how to open the browser editor on the result (:mod:`.pipeline`).
:mod:`.config` is torch-free: ``demo --help`` reads it.
"""

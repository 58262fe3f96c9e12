"""Writes the exploration notebooks in notebooks/ (outputs stripped). The notebooks hold no
logic: they call sim3d and semial. Re-run after editing the cells below:

    .venv/bin/python scripts/make_notebooks.py
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parents[1] / "notebooks"

SETUP = """import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np
import matplotlib.pyplot as plt
%matplotlib inline"""

NOTEBOOKS = {
    "01_scenes_and_rendering": [
        "# Scenes and rendering\nA procedural town, its terrain mesh, and RGB-D + label frames"
        " rendered from a nadir and an oblique pose.",
        SETUP,
        """from sim3d.recipes import resolve_scene
scene = resolve_scene("smoke")  # a 120 m target-style town, built once and cached
print(scene.name, scene.size_m, scene.gsd, "m/px")
print({k: round(v, 3) for k, v in scene.class_fractions().items()})""",
        """fig, ax = plt.subplots(1, 3, figsize=(15, 5))
ax[0].imshow(scene.rgb); ax[0].set_title("orthomosaic")
ax[1].imshow(scene.classes.colourise(scene.labels)); ax[1].set_title("labels")
ax[2].imshow(scene.dsm, cmap="terrain"); ax[2].set_title("DSM (m)")""",
        """from sim3d.camera import Intrinsics, camera_pose
from sim3d.images import depth_preview
from sim3d.render import Renderer
renderer = Renderer(scene)
K = Intrinsics.from_fov(200, 200, 90)
frames = renderer.render_many([camera_pose(60, 60, 30), camera_pose(60, 30, 25, pitch_deg=45)], K)
fig, ax = plt.subplots(2, 3, figsize=(12, 8))
for row, f in zip(ax, frames):
    row[0].imshow(f.rgb)
    row[1].imshow(depth_preview(f.depth))
    row[2].imshow(scene.classes.colourise(f.labels))""",
        """from sim3d.mesh import terrain_mesh
mesh = terrain_mesh(scene, step=4)
print(mesh.num_triangles, "triangles")""",
    ],
    "02_voxel_mapping": [
        "# Voxel mapping\nFuse ground-truth one-hot frames into a voxel map, render it back"
        " from a pose never flown, and look at its layers from above.",
        SETUP,
        """from sim3d.recipes import resolve_scene
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from semial.mapping import VoxelMapConfig, topdown_layers
scene = resolve_scene("smoke")
sx, sy = scene.size_m
vmap = VoxelMapConfig(resolution_xy=0.5, resolution_z=0.5).build([0, 0, -3], [sx, sy, 60], 6)
renderer = Renderer(scene)
K = Intrinsics.from_fov(160, 160, 90)
for x in (30, 60, 90):
    for y in (30, 60, 90):
        f = renderer.render(camera_pose(x, y, 30), K)
        probs = np.eye(6, dtype=np.float32)[np.where(f.valid, f.labels, 0)]
        unc = np.full(f.depth.shape, x / 100, np.float32)  # a made-up uncertainty landscape
        vmap.fuse(f.depth, f.pose, K, probs, unc)
print(vmap.num_voxels, "voxels", vmap.nbytes / 1e6, "MB")""",
        """view = vmap.render(camera_pose(45, 75, 35), K)
truth = renderer.render(camera_pose(45, 75, 35), K)
agree = (view.labels == truth.labels)[view.observed].mean()
print(f"{100 * agree:.1f} % of observed pixels carry the true label")
fig, ax = plt.subplots(1, 2, figsize=(10, 5))
ax[0].imshow(scene.classes.colourise(view.labels)); ax[0].set_title("map rendered")
ax[1].imshow(scene.classes.colourise(truth.labels)); ax[1].set_title("ground truth")""",
        """layers = topdown_layers(vmap)
fig, ax = plt.subplots(1, 3, figsize=(15, 5))
ax[0].imshow(scene.classes.colourise(layers["labels"].T[::-1])); ax[0].set_title("belief")
ax[1].imshow(layers["uncertainty"].T[::-1]); ax[1].set_title("uncertainty")
ax[2].imshow(layers["hits"].T[::-1]); ax[2].set_title("hits")""",
    ],
    "03_planners": [
        "# Planners\nEvery registered planner flies one short mission on the same map;"
        " their paths side by side.",
        SETUP,
        """from sim3d.recipes import resolve_scene
from sim3d.camera import Intrinsics, camera_pose
from sim3d.flight import Budget
from sim3d.render import Renderer
from semial.mapping import VoxelMapConfig
from semial.planning import PLANNERS, PlanningContext, planner_config
scene = resolve_scene("smoke")
sx, sy = scene.size_m
K = Intrinsics.from_fov(96, 96, 90)
renderer = Renderer(scene)
base = PlanningContext.from_scene(scene, intrinsics=K)""",
        """import dataclasses
def fly(name, budget_s=120.0, seed=0):
    vmap = VoxelMapConfig(resolution_xy=1.0, resolution_z=1.0).build([0, 0, -3], [sx, sy, 60], 6)
    ctx = dataclasses.replace(base, map=vmap)
    planner = planner_config(name).build(ctx)
    rng = np.random.default_rng(seed)
    position, budget, path = np.array([20.0, 20.0, 30.0]), Budget(budget_s), []
    while True:
        f = renderer.render(camera_pose(*position), K)
        probs = np.eye(6, dtype=np.float32)[np.where(f.valid, f.labels, 0)]
        unc = np.where(f.labels == 1, 0.9, 0.1).astype(np.float32)  # buildings uncertain
        vmap.fuse(f.depth, f.pose, K, probs, unc)
        leg = planner.next_leg(ctx, position, budget.remaining_s, rng)
        if leg is None:
            return np.concatenate(path) if path else position[None]
        budget.charge(leg.time_s)
        path.append(leg.points)
        position = leg.points[-1]

paths = {name: fly(name) for name in PLANNERS}""",
        """fig, axes = plt.subplots(1, len(paths), figsize=(4 * len(paths), 4))
for ax, (name, pts) in zip(axes, paths.items()):
    ax.imshow(scene.rgb, extent=(0, sx, 0, sy))
    ax.plot(pts[:, 0], pts[:, 1], "m-o", ms=3)
    ax.set_title(name)""",
    ],
    "04_campaign": [
        "# A tiny campaign\nOne short smoke-preset mission with re-training and evaluation,"
        " then its report.",
        SETUP,
        """import tempfile
from pathlib import Path
from semial.campaign import campaign_preset, run_campaign, with_overrides
out = Path(tempfile.mkdtemp()) / "run"
config = with_overrides(campaign_preset("smoke"), {"missions": 1, "planner": "frontier",
                                                   "mission": {"budget_s": 60.0}})
result = run_campaign(config, out, progress=False)
result.rows""",
        """from semial.analysis.report import write_report
report = write_report([out], out / "report")
print(report.read_text())""",
        """from IPython.display import Image
Image(filename=str(out / "report" / f"paths_{out.name}.png"))""",
    ],
}


def main() -> None:
    ROOT.mkdir(exist_ok=True)
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook()
        nb.cells = [new_markdown_cell(cells[0])] + [new_code_cell(c) for c in cells[1:]]
        nb.metadata["kernelspec"] = {
            "name": "python3",
            "display_name": "Python 3",
            "language": "python",
        }
        nbformat.write(nb, ROOT / f"{name}.ipynb")
        print("wrote", ROOT / f"{name}.ipynb")


if __name__ == "__main__":
    main()

"""Renders a grid of shape-library instances to a PNG (docs/images/shapes.png).

    cargo run --release -p obm-world --example export_meshes -- /tmp/meshes
    pip install matplotlib && python3 tools/render_shapes.py /tmp/meshes docs/images/shapes.png

Rows are classes; columns are training instances 0-2 and test instances 10-12.
"""
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

CLASSES = ["plant", "cushion", "basket", "table_lamp", "trash_can", "bowl", "mug"]
INSTANCES = [0, 1, 2, 10, 11, 12]


def load_obj(path):
    vertices, faces = [], []
    for line in open(path):
        parts = line.split()
        if parts and parts[0] == "v":
            vertices.append([float(x) for x in parts[1:]])
        elif parts and parts[0] == "f":
            faces.append([int(x) - 1 for x in parts[1:]])
    return np.array(vertices), np.array(faces)


def main(mesh_dir, out):
    fig = plt.figure(figsize=(12, 14))
    for r, cls in enumerate(CLASSES):
        for k, i in enumerate(INSTANCES):
            v, f = load_obj(f"{mesh_dir}/{cls}-{i}.obj")
            tri = v[f]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
            shade = 0.3 + 0.7 * np.clip(n @ np.array([0.4, -0.5, 0.77]), 0, 1)
            colors = np.stack([shade * 0.3, shade * 0.6, shade * 0.9, np.ones_like(shade)], 1)
            ax = fig.add_subplot(len(CLASSES), len(INSTANCES), r * len(INSTANCES) + k + 1, projection="3d")
            ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolor="none"))
            ax.set_xlim(-0.08, 0.08)
            ax.set_ylim(-0.08, 0.08)
            ax.set_zlim(0, 0.16)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(25, -60)
            ax.set_axis_off()
            ax.set_title(f"{cls}-{i}" + (" (test)" if i >= 10 else ""), fontsize=8)
    plt.tight_layout()
    plt.savefig(out, dpi=70)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

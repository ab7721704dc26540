#!/usr/bin/env python3
"""Convert the Poppy Humanoid's STL meshes to the OBJ files in ``models/meshes/``.

Usage (from the repository root)::

    python models/convert_meshes.py [path/to/poppy/meshes] [-o models/meshes]

Drake reads OBJ (and VTK, glTF) for collision geometry, STL only for visuals, so the project ships
OBJ. For each upper-body link ``L`` of the source directory (default ``../shared/poppy/meshes``,
the poppy-humanoid repository's ``hardware/URDF/meshes`` at commit d66c8fb; CC BY-SA 4.0, see
``models/README.md``) this writes

- ``L_visual.obj``: the visual mesh, vertex-clustered (:func:`cluster`) down to at most
  :data:`MAX_VISUAL_TRIANGLES` triangles (the grid cell is the smallest that gets there) and
  written to 10 µm, so that the repository and the Meshcat recordings stay small;
- ``L_respondable.obj``: the low-poly collision ("respondable") mesh, unchanged but for merging
  the STL's repeated vertices, written to 0.1 µm.

Binary and ASCII STL are read; units are metres in the link frame, as in the source. Only numpy
and the standard library are used.
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SOURCE = REPO_ROOT.parent / "shared" / "poppy" / "meshes"
DEFAULT_OUT = REPO_ROOT / "models" / "meshes"
MAX_VISUAL_TRIANGLES = 1500


def read_stl(path: Path) -> np.ndarray:
    """The triangles of an STL file, (T, 3, 3) float64 (binary: 80-byte header, uint32 count,
    50 bytes per triangle; ASCII: ``vertex x y z`` lines)."""
    data = path.read_bytes()
    if len(data) >= 84:
        (count,) = struct.unpack("<I", data[80:84])
        if len(data) == 84 + 50 * count:
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=count, offset=84)
            return rec["v"].astype(np.float64)
    text = data.decode("ascii", errors="strict")
    if not text.lstrip().lower().startswith("solid"):
        raise ValueError(f"{path}: neither a binary STL (size mismatch) nor an ASCII one")
    verts = [tuple(float(x) for x in line.split()[1:4]) for line in text.splitlines() if line.strip().startswith("vertex")]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: ASCII STL with {len(verts)} vertices, not a multiple of 3")
    return np.array(verts, dtype=np.float64).reshape(-1, 3, 3)


def indexed(triangles: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices (rounded to ``decimals``) and faces; degenerate and repeated faces dropped."""
    V, inverse = np.unique(np.round(triangles.reshape(-1, 3), decimals), axis=0, return_inverse=True)
    F = inverse.reshape(-1, 3)
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    _, first = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    F = F[np.sort(first)]
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3)


def cluster(V: np.ndarray, F: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: the vertices of a grid cell merge into the one farthest from the mesh's
    centre (a mean would pull the outline in; this keeps corners and thin parts out)."""
    keys = np.floor((V - V.min(axis=0)) / cell).astype(np.int64)
    _, label = np.unique(keys, axis=0, return_inverse=True)
    label = label.ravel()
    reach = np.linalg.norm(V - 0.5 * (V.min(axis=0) + V.max(axis=0)), axis=1)
    order = np.lexsort((-reach, label))  # by cluster, farthest first
    first = order[np.r_[True, label[order][1:] != label[order][:-1]]]
    W = V[first[np.argsort(label[first])]]
    G = label[F]
    G = G[(G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])]
    _, first = np.unique(np.sort(G, axis=1), axis=0, return_index=True)
    G = G[np.sort(first)]
    used, G = np.unique(G, return_inverse=True)
    return W[used], G.reshape(-1, 3)


def decimate(V: np.ndarray, F: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """The finest clustering (bisection on the cell size) with at most ``max_triangles``."""
    if len(F) <= max_triangles:
        return V, F
    lo, hi = 0.0, float(np.ptp(V, axis=0).max())
    best = cluster(V, F, hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        W, G = cluster(V, F, mid)
        if len(G) <= max_triangles:
            hi, best = mid, (W, G)
        else:
            lo = mid
    return best


def write_obj(path: Path, V: np.ndarray, F: np.ndarray, decimals: int, comment: str) -> None:
    fmt = f"{{:.{decimals}f}}"
    lines = [f"# {comment}"]
    lines += ["v " + " ".join(fmt.format(x) + "" for x in v) for v in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    text = "\n".join(lines) + "\n"
    path.write_text(text.replace("-0.0000000 ", "0.0000000 ").replace("-0.00000 ", "0.00000 "))


def convert(source: Path, out: Path) -> list[Path]:
    """Convert every ``*_visual`` and ``*_respondable`` STL of ``source`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stl in sorted(p for p in source.iterdir() if p.suffix.lower() == ".stl"):
        stem = stl.stem  # e.g. chest_visual, head_respondable (the source mixes .STL and .stl)
        triangles = read_stl(stl)
        note = f"{stl.name} of the Poppy Humanoid (poppy-project, CC BY-SA 4.0), converted by models/convert_meshes.py"
        if stem.endswith("_visual"):
            V, F = decimate(*indexed(triangles, 6), MAX_VISUAL_TRIANGLES)
            write_obj(out / f"{stem}.obj", V, F, 5, f"{note}; {len(triangles)} -> {len(F)} triangles")
        elif stem.endswith("_respondable"):
            V, F = indexed(triangles, 7)
            write_obj(out / f"{stem}.obj", V, F, 7, f"{note}; {len(F)} triangles")
        else:
            continue
        written.append(out / f"{stem}.obj")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", type=Path, default=DEFAULT_SOURCE, help="directory of the STL meshes")
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUT, help="output directory")
    args = parser.parse_args(argv)
    for path in convert(args.source, args.output):
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Collision models: convex decomposition (CoACD) of a visual mesh, cached on disk by content.

MuJoCo collides meshes through their convex hulls, so a bowl given as one mesh is a solid
dome. Each object therefore collides through convex pieces: the hull itself when the mesh
is nearly convex (solidity >= ``convex_solidity``), else CoACD's approximate convex
decomposition, which keeps thin walls and handles open (V-HACD fills them). Decompositions
take seconds, so they are cached under ``cache_dir()/collision/`` keyed by the mesh bytes
and the decomposition settings: a catalogue is decomposed once per machine.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from vbes.files import atomic_write_bytes, cache_dir

Piece = tuple[np.ndarray, np.ndarray]  # (vertices V x 3, faces F x 3)


@dataclass(frozen=True)
class DecompositionConfig:
    """CoACD settings (see its README); the defaults decompose a 2,000-face bowl in ~4 s."""

    convex_solidity: float = 0.95
    """Meshes whose volume is at least this fraction of their hull's volume use the hull."""
    threshold: float = 0.05
    """CoACD's concavity threshold (smaller: more, tighter pieces)."""
    max_pieces: int = 24
    preprocess_resolution: int = 30
    mcts_iterations: int = 60
    mcts_max_depth: int = 2
    mcts_nodes: int = 10
    resolution: int = 1000
    seed: int = 0


def pack_pieces(pieces: list[Piece] | tuple[Piece, ...]) -> dict[str, np.ndarray]:
    """Pieces as three flat arrays (for npz files)."""
    return {
        "piece_vertices": np.concatenate([v for v, _ in pieces]).astype(np.float64),
        "piece_faces": np.concatenate([f for _, f in pieces]).astype(np.int32),
        "piece_counts": np.array([[len(v), len(f)] for v, f in pieces], dtype=np.int64),
    }


def unpack_pieces(arrays: dict[str, np.ndarray] | np.lib.npyio.NpzFile) -> tuple[Piece, ...]:
    pieces, vo, fo = [], 0, 0
    verts, faces = arrays["piece_vertices"], arrays["piece_faces"]
    for nv, nf in arrays["piece_counts"]:
        pieces.append((verts[vo : vo + nv].copy(), faces[fo : fo + nf].astype(np.int64)))
        vo, fo = vo + nv, fo + nf
    return tuple(pieces)


def solidity(mesh: trimesh.Trimesh) -> float:
    """Mesh volume over convex-hull volume: 1 for convex shapes, small for thin shells."""
    hull = mesh.convex_hull.volume
    return float(abs(mesh.volume) / hull) if hull > 0 else 0.0


def _mesh_key(vertices: np.ndarray, faces: np.ndarray, config: DecompositionConfig) -> str:
    import coacd

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(repr((sorted(asdict(config).items()), getattr(coacd, "__version__", "?"))).encode())
    return h.hexdigest()[:24]


def _hull_piece(points: np.ndarray) -> Piece | None:
    try:
        hull = trimesh.Trimesh(points).convex_hull
    except Exception:  # qhull refuses coplanar or too few points
        return None
    if hull.volume <= 1e-10:
        return None
    return np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64)


def decompose(
    vertices: np.ndarray,
    faces: np.ndarray,
    config: DecompositionConfig | None = None,
    cache: Path | None = None,
) -> tuple[Piece, ...]:
    """Convex pieces for a watertight mesh, from the cache when this mesh was seen before."""
    config = config or DecompositionConfig()
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if solidity(mesh) >= config.convex_solidity:
        piece = _hull_piece(np.asarray(vertices))
        if piece is None:
            raise ValueError("mesh has a zero-volume convex hull")
        return (piece,)
    path = (cache or cache_dir()) / "collision" / f"{_mesh_key(vertices, faces, config)}.npz"
    if path.exists():
        try:
            with np.load(path) as arrays:
                return unpack_pieces(arrays)
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)  # a corrupt cache entry is recomputed, not trusted
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32)),
        threshold=config.threshold,
        max_convex_hull=config.max_pieces,
        preprocess_mode="auto",
        preprocess_resolution=config.preprocess_resolution,
        resolution=config.resolution,
        mcts_iterations=config.mcts_iterations,
        mcts_max_depth=config.mcts_max_depth,
        mcts_nodes=config.mcts_nodes,
        seed=config.seed,
    )
    pieces = [p for p in (_hull_piece(np.asarray(v)) for v, _ in parts) if p is not None]
    if not pieces:
        raise ValueError("convex decomposition produced no piece with volume")
    buf = io.BytesIO()
    np.savez(buf, **pack_pieces(pieces))
    atomic_write_bytes(path, buf.getvalue())
    return tuple(pieces)

"""Ground-truth files beside a simulated session: ``ground_truth.json`` and the true surface.

A real session has no ground truth, so it never goes inside ``session.mcap``: it is written
beside it as ``ground_truth.json`` with the body's true surface as ``ground_truth_surface.ply``
(binary PLY, ``base`` frame, at rest), referenced from the JSON by its SHA-256.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import open3d as o3d

from formats.session_folder import GROUND_TRUTH_FILE, GROUND_TRUTH_SURFACE_FILE
from formats.topics import Frames
from simulator.bodies.meshing import MeshRaycaster
from simulator.ground_truth.model import GroundTruth, GroundTruthError, SurfaceRef
from simulator.ground_truth.schema import ground_truth_from_dict, ground_truth_to_dict

if TYPE_CHECKING:
    from simulator.scene import SceneMesh

FloatArray = npt.NDArray[np.float64]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_ground_truth(
    gt: GroundTruth,
    directory: str | Path,
    *,
    surface: SceneMesh | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``ground_truth.json`` (and ``ground_truth_surface.ply`` from ``surface``, in base).

    Parameters
    ----------
    gt : GroundTruth
        From :func:`compute_ground_truth`.
    directory : path
        The simulated session's folder (beside ``session.mcap``, never inside it).
    surface : SceneMesh, optional
        The true body surface in ``base`` at rest (``PlacedBody.body_mesh``); written as a
        binary PLY with vertex colours, and referenced with its SHA-256 from the JSON.
    overwrite : bool
        Replace existing files instead of refusing.

    Returns
    -------
    Path
        The JSON file written.

    """
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / GROUND_TRUTH_FILE
    ply_path = out_dir / GROUND_TRUTH_SURFACE_FILE
    for p in (json_path, ply_path) if surface is not None else (json_path,):
        if p.exists() and not overwrite:
            raise GroundTruthError(f"{p} exists; refusing to overwrite it (pass overwrite=True)")
    doc_gt = gt
    if surface is not None:
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(surface.vertices),
            o3d.utility.Vector3iVector(surface.triangles),
        )
        mesh.vertex_colors = o3d.utility.Vector3dVector(surface.vertex_colors)
        # Written under a temporary name and renamed: a reader never sees half a file.
        tmp_ply = ply_path.with_name(f".{ply_path.name}.partial.ply")
        if not o3d.io.write_triangle_mesh(tmp_ply, mesh, write_ascii=False):
            raise GroundTruthError(f"could not write the true surface to {ply_path}")
        tmp_ply.replace(ply_path)
        doc_gt = replace(
            gt,
            surface=SurfaceRef(
                file=GROUND_TRUTH_SURFACE_FILE,
                sha256=_sha256(ply_path),
                frame=Frames.BASE,
                vertices=len(surface.vertices),
                triangles=len(surface.triangles),
            ),
        )
    text = json.dumps(ground_truth_to_dict(doc_gt), indent=1, allow_nan=False)
    tmp_json = json_path.with_name(f".{json_path.name}.partial")
    tmp_json.write_text(text + "\n", encoding="utf-8")
    tmp_json.replace(json_path)
    return json_path


def load_ground_truth(path: str | Path) -> GroundTruth:
    """Read ``ground_truth.json`` (give the file or the folder that holds it)."""
    p = Path(path)
    if p.is_dir():
        p = p / GROUND_TRUTH_FILE
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise GroundTruthError(
            f"no ground truth at {p}: only simulated sessions have one "
            "(auscult sim session writes it beside session.mcap)"
        ) from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GroundTruthError(f"cannot read the ground truth {p}: {err}") from err
    return ground_truth_from_dict(doc, origin=str(p))


def load_true_surface(
    gt: GroundTruth, directory: str | Path
) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    """Vertices (N, 3) in ``base`` and triangles (M, 3) of the true surface, checked by SHA-256."""
    if gt.surface is None:
        raise GroundTruthError("this ground truth was written without its surface file")
    p = Path(directory) / gt.surface.file
    if not p.is_file():
        raise GroundTruthError(f"the true surface {p} is missing")
    digest = _sha256(p)
    if digest != gt.surface.sha256:
        raise GroundTruthError(
            f"{p} has SHA-256 {digest[:12]}..., the ground truth expects "
            f"{gt.surface.sha256[:12]}...: the file was changed or belongs to another session"
        )
    mesh = o3d.io.read_triangle_mesh(p)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    t = np.asarray(mesh.triangles, dtype=np.int32)
    if len(v) != gt.surface.vertices or len(t) != gt.surface.triangles:
        raise GroundTruthError(
            f"{p} does not have the vertex/triangle counts the ground truth records"
        )
    return v, t


def distance_to_surface_m(
    vertices: FloatArray, triangles: npt.NDArray[np.int32], points: npt.ArrayLike
) -> FloatArray:
    """Unsigned distance (N,) of points to a surface (e.g. a landing error's normal part)."""
    return MeshRaycaster(vertices, triangles).distance(points)

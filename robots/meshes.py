"""Browser-weight robot meshes: decimated copies of heavy visual meshes, made once and cached on disk.

The ANYmal + Kinova visual meshes hold ~900k vertices, too many to stream to a browser. Each source mesh
file is decimated with ``fast_simplification`` (quadric edge collapse) to a face budget, its texture or
material colour baked into vertex colours first, and written as a ``.glb`` into a cache folder outside
git (``$HANDOVER_STUDIO_CACHE/meshes``, else ``$XDG_CACHE_HOME/handover-studio/meshes``, else
``~/.cache/handover-studio/meshes``), keyed by the source file's SHA-256 and the budget. Writes are
atomic, so concurrent processes may share the cache.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import threading
from pathlib import Path

import numpy as np
import trimesh

from pipelines.common.errors import HandoverStudioError

log = logging.getLogger("handover_studio.robots")
CACHE_VERSION = 2
DEFAULT_MAX_FACES = 4000  # per source file; the ANYmal + Kinova robot ends near 40k vertices
MIN_FACES = 150  # per geometry: small parts keep their shape
_LOCK = threading.Lock()
_DIGESTS: dict[tuple[str, int, int], str] = {}


class MeshError(HandoverStudioError):
    """A mesh file that cannot be read or simplified."""


def mesh_cache_dir() -> Path:
    """Where simplified meshes are kept (created on demand)."""
    if os.environ.get("HANDOVER_STUDIO_CACHE"):
        base = Path(os.environ["HANDOVER_STUDIO_CACHE"]).expanduser()
    elif os.environ.get("XDG_CACHE_HOME"):
        base = Path(os.environ["XDG_CACHE_HOME"]).expanduser() / "handover-studio"
    else:
        base = Path.home() / ".cache" / "handover-studio"
    return base / "meshes"


def _digest(path: Path) -> str:
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    d = _DIGESTS.get(key)
    if d is None:
        h = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        d = h.hexdigest()
        _DIGESTS[key] = d
    return d


def _material_color(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """The one RGBA colour of a textured or material-coloured mesh (the mean texel colour for image textures)."""
    visual = mesh.visual
    if not isinstance(visual, trimesh.visual.TextureVisuals):
        return None
    material = visual.material
    has_image = (
        getattr(material, "image", None) is not None
        or getattr(material, "baseColorTexture", None) is not None
    )
    if has_image and visual.uv is not None:
        try:
            sampled = np.asarray(visual.to_color().vertex_colors, dtype=np.float64)
            return np.round(sampled.mean(axis=0)).astype(np.uint8)
        except Exception:  # a texture trimesh cannot sample: use the material colour
            pass
    main = getattr(material, "main_color", None)
    return None if main is None else np.asarray(main, dtype=np.uint8)


def simplify_mesh(mesh: trimesh.Trimesh, target_faces: int) -> trimesh.Trimesh:
    """``mesh`` decimated to about ``target_faces`` faces, keeping its look.

    A textured / material-coloured mesh keeps one PBR material of its colour (yourdfpy leaves
    materials alone, as it does with the original's textures); a vertex-coloured mesh keeps vertex
    colours, carried over from the nearest source vertex.
    """
    import fast_simplification
    from scipy.spatial import cKDTree

    material_color = _material_color(mesh)
    vertex_colors = None
    visual = mesh.visual
    if material_color is None and isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind:
        vertex_colors = np.asarray(visual.vertex_colors, dtype=np.uint8)
    base = trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=vertex_colors, process=False)
    base_colors = None if vertex_colors is None else np.asarray(base.visual.vertex_colors)  # type: ignore[union-attr]
    base.merge_vertices()  # DAE exports duplicate every vertex per face
    n_faces = len(base.faces)
    if n_faces > target_faces and n_faces > 4:
        verts, faces = fast_simplification.simplify(
            np.asarray(base.vertices, dtype=np.float32),
            np.asarray(base.faces, dtype=np.int64),
            target_reduction=1.0 - target_faces / n_faces,
        )
        verts = np.asarray(verts, dtype=np.float64)
    else:
        verts, faces = np.asarray(base.vertices), np.asarray(base.faces)
    out = trimesh.Trimesh(verts, faces, process=False)
    if material_color is not None:
        src = getattr(mesh.visual, "material", None)
        out.visual = trimesh.visual.TextureVisuals(
            material=trimesh.visual.material.PBRMaterial(
                baseColorFactor=material_color,
                metallicFactor=getattr(src, "metallicFactor", None),
                roughnessFactor=getattr(src, "roughnessFactor", None),
            )
        )
    elif base_colors is not None:
        _, idx = cKDTree(np.asarray(base.vertices)).query(verts)
        out.visual = trimesh.visual.ColorVisuals(out, vertex_colors=base_colors[idx])
    return out


def simplify_file(src: Path, max_faces: int = DEFAULT_MAX_FACES) -> trimesh.Scene:
    """All geometries of one mesh file (scene transforms applied), decimated to ``max_faces`` in total."""
    try:
        loaded: trimesh.Scene = trimesh.load(str(src), force="scene")  # type: ignore[assignment]
    except Exception as e:
        raise MeshError(f"mesh {src}: cannot read it: {e}") from None
    meshes = [m for m in loaded.dump(concatenate=False) if isinstance(m, trimesh.Trimesh) and len(m.faces)]
    total = sum(len(m.faces) for m in meshes)
    ratio = min(1.0, max_faces / total) if total else 1.0
    scene = trimesh.Scene()
    for i, m in enumerate(meshes):
        target = max(MIN_FACES, int(round(len(m.faces) * ratio)))
        scene.add_geometry(simplify_mesh(m, target), geom_name=f"part{i}")
    return scene


def simplified_mesh_path(src: str | Path, *, max_faces: int = DEFAULT_MAX_FACES) -> Path:
    """Path of the cached ``.glb`` decimated copy of mesh file ``src``, made on first use."""
    src = Path(src)
    if not src.is_file():
        raise MeshError(f"mesh {src} not found")
    digest = _digest(src)
    out_dir = mesh_cache_dir()
    out = out_dir / f"{src.stem}-{digest[:16]}-f{max_faces}-v{CACHE_VERSION}.glb"
    if out.is_file():
        return out
    with _LOCK:
        if out.is_file():
            return out
        scene = simplify_file(src, max_faces)
        if not scene.geometry:  # nothing trimesh can read as triangles: leave the file as it is
            log.debug("mesh %s has no triangle geometry; not simplified", src)
            return src
        out_dir.mkdir(parents=True, exist_ok=True)
        data = scene.export(file_type="glb")
        fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, out)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return out


def scene_vertex_count(scene: trimesh.Scene | None) -> int:
    """Vertices of every geometry in ``scene`` (each geometry counted once, as a browser receives it)."""
    if scene is None:
        return 0
    return int(sum(len(g.vertices) for g in scene.geometry.values() if hasattr(g, "vertices")))

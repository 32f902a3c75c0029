"""Bounds on what a config or an input file may ask for: memory, mesh files, paths.

Everything here runs before any rendering, so a config that would exhaust the machine, a mesh
that would take minutes to parse, or a path that would write outside ``--out`` is refused with
a :class:`~synth.errors.ConfigError` that names the key (exit code 2), not discovered half-way
through a 10k-sample run.

Memory model
------------
Mitsuba's LLVM variant renders a whole image in one wavefront of ``W * H * spp`` lanes. Its
path state lives in registers of one fused kernel (symbolic loops), so what is materialised per
lane is tiny; the peak resident size of a worker is dominated by the per-pixel arrays (films,
the passes of both cameras, the GT AOVs, the camera pipeline). It is modelled as::

    peak = BASE + W * H * PER_PIXEL + W * H * max(projector_spp, ambient_spp) * PER_LANE

with constants fitted as upper bounds (within ~20 %) to the measured peak RSS of one-sample
``synth generate --workers 1`` runs on a 2-core x86 machine (:data:`MEMORY_CALIBRATION`).
Raising the wavefront from 0.02 M to 23.6 M lanes added no more than ~11 MiB, hence the small
``PER_LANE_BYTES``. All workers render at once, so a run plans ``workers * peak``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from synth.errors import ConfigError

#: Peak RSS of one worker with nothing rendered yet (Python, Mitsuba, Dr.Jit/LLVM, pattern).
BASE_BYTES = 310 * 2**20
#: Bytes per lane of the wavefront (``W*H*spp``) at its peak (an upper bound, see above).
PER_LANE_BYTES = 2
#: Bytes per camera pixel independent of spp: passes, GT, films, the camera pipeline's arrays.
PER_PIXEL_BYTES = 900

#: Measured peak RSS (``ru_maxrss``) of one-sample ``synth generate`` runs (default config,
#: llvm_ad_spectral, 2 Dr.Jit threads) the constants above are fitted to:
#: (width_px, height_px, projector_spp, ambient_spp, measured MiB).
MEMORY_CALIBRATION: tuple[tuple[int, int, int, int, int], ...] = (
    (96, 60, 4, 4, 312),
    (192, 120, 4, 1024, 324),
    (384, 240, 4, 16, 376),
    (384, 240, 16, 16, 376),
    (384, 240, 4, 64, 376),
    (480, 300, 4, 64, 420),
    (768, 480, 4, 16, 530),
)

#: Fraction of the physical memory all workers together may plan to use.
MEMORY_FRACTION = 0.8

#: Defaults of :func:`check_mesh_file` for user mesh folders.
MAX_MESH_BYTES = 256 * 2**20
MAX_MESH_FACES = 2_000_000


@dataclass(frozen=True)
class MemoryEstimate:
    """Planned peak resident memory of a run (bytes)."""

    per_worker_bytes: int
    workers: int
    physical_bytes: int | None

    @property
    def total_bytes(self) -> int:
        return self.per_worker_bytes * self.workers

    @property
    def limit_bytes(self) -> int | None:
        return None if self.physical_bytes is None else int(self.physical_bytes * MEMORY_FRACTION)

    @property
    def fits(self) -> bool:
        return self.limit_bytes is None or self.total_bytes <= self.limit_bytes

    def describe(self) -> str:
        phys = "unknown" if self.physical_bytes is None else format_bytes(self.physical_bytes)
        return (
            f"memory ~{format_bytes(self.per_worker_bytes)} per worker x {self.workers} = "
            f"{format_bytes(self.total_bytes)} of {phys} physical"
        )


def format_bytes(n: float) -> str:
    """``1536 * 2**20`` -> ``'1.5 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def physical_memory_bytes() -> int | None:
    """Physical memory of this machine (``os.sysconf``), or None where it cannot be read."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def render_peak_bytes(width_px: int, height_px: int, projector_spp: int, ambient_spp: int) -> int:
    """Modelled peak RSS (bytes) of one worker rendering one sample (see the module docstring)."""
    pixels = int(width_px) * int(height_px)
    lanes = pixels * max(int(projector_spp), int(ambient_spp))
    return int(BASE_BYTES + pixels * PER_PIXEL_BYTES + lanes * PER_LANE_BYTES)


def estimate_memory(cfg, rig, workers: int = 1) -> MemoryEstimate:
    """The :class:`MemoryEstimate` of ``synth generate`` with ``workers`` concurrent workers."""
    per = render_peak_bytes(rig.left.width_px, rig.left.height_px, cfg.render.projector_spp, cfg.render.ambient_spp)
    return MemoryEstimate(per, max(1, int(workers)), physical_memory_bytes())


def check_memory(estimate: MemoryEstimate) -> None:
    """Refuse a run whose planned peak memory exceeds :data:`MEMORY_FRACTION` of the machine."""
    if estimate.fits:
        return
    raise ConfigError(
        f"render.ambient_spp / render.projector_spp / rig.resolution_scale: this run needs about "
        f"{estimate.describe()} (limit {MEMORY_FRACTION:.0%}); lower rig.resolution_scale, the spp, "
        f"or --workers"
    )


# --------------------------------------------------------------------------------------------
# Disk
# --------------------------------------------------------------------------------------------

#: Bytes per camera pixel of each file group of a sample (both views), from the sizes of a
#: full-resolution ``paper.yaml`` sample (1920x1200, 90.9 MB; README "Cost of a paper-sized
#: dataset"), cut by the later encodings at their largest reported saving (PNGs at zlib level 9:
#: images -13 %, PPN -8 %, masks -60 %; ``half_noise_matched`` passes -30 %). Tiny renders
#: compress worse (a 96x60 sample measured 350 kB, 61 B/px), so the estimate is low rather than
#: high: a run is refused only when it certainly does not fit.
DISK_BYTES_PER_PIXEL = {
    "linear_passes": 12.2,  # proj*.exr (with the primaries' split) + amb*.exr: (8.98 + 8.51) x 0.7
    "disparity": 8.0,  # disp0/1.pfm: float32, exact
    "ppn": 6.88,  # ppn*.exr 4.56 + ppn*.png 2.52 x 0.92
    "raw": 2.17,
    "images": 1.55,  # 1.78 x 0.87
    "normals": 1.5,
    "depth_masks": 1.0,
}
#: Bytes per sample that do not scale with the pixels (meta.json, scene.yaml, calib.txt; measured
#: 36 KB on a 96x60 sample).
DISK_BYTES_PER_SAMPLE = 36_000
#: Bytes at a dataset root (the pattern files, config, dataset.json; 4.7 MB measured).
DISK_BYTES_PER_DATASET = 5_000_000


def sample_disk_bytes(cfg, rig) -> int:
    """Estimated bytes of one sample folder under ``cfg.export`` (see :data:`DISK_BYTES_PER_PIXEL`)."""
    ex = cfg.export
    groups = {"disparity", "images", "depth_masks"}
    groups |= {g for g, on in (("linear_passes", ex.write_linear_passes), ("ppn", ex.write_ppn),
                               ("raw", ex.write_raw), ("normals", ex.write_normals)) if on}
    pixels = int(rig.left.width_px) * int(rig.left.height_px)
    return int(DISK_BYTES_PER_SAMPLE + pixels * sum(DISK_BYTES_PER_PIXEL[g] for g in groups))


def free_disk_bytes(path: str | Path) -> int | None:
    """Free bytes (for this user) on the file system of ``path`` or its nearest existing parent;
    None where that cannot be told."""
    import shutil

    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        usage = shutil.disk_usage(p)
    except OSError:
        return None
    return int(usage.free) if usage.total > 0 else None  # a pseudo file system (/proc) has no size


@dataclass(frozen=True)
class DiskEstimate:
    """Planned bytes of a run against the free space where it writes."""

    per_sample_bytes: int
    samples: int
    free_bytes: int | None
    new_dataset: bool = True

    @property
    def total_bytes(self) -> int:
        return self.per_sample_bytes * self.samples + (DISK_BYTES_PER_DATASET if self.new_dataset else 0)

    @property
    def fits(self) -> bool:
        return self.free_bytes is None or self.total_bytes <= self.free_bytes

    def describe(self) -> str:
        free = "unknown" if self.free_bytes is None else format_bytes(self.free_bytes)
        return (f"disk ~{format_bytes(self.per_sample_bytes)} per sample x {self.samples} = "
                f"{format_bytes(self.total_bytes)} of {free} free")


def estimate_disk(cfg, rig, samples: int, out: str | Path, new_dataset: bool = True) -> DiskEstimate:
    """The :class:`DiskEstimate` of writing ``samples`` samples of ``cfg`` under ``out``."""
    return DiskEstimate(sample_disk_bytes(cfg, rig), max(0, int(samples)), free_disk_bytes(out), new_dataset)


def check_disk(estimate: DiskEstimate, what: str = "--num") -> None:
    """Refuse a run that cannot fit on the disk it writes to, before anything renders."""
    if estimate.fits:
        return
    room = max(0, (int(estimate.free_bytes or 0) - DISK_BYTES_PER_DATASET) // max(1, estimate.per_sample_bytes))
    raise ConfigError(
        f"{what} {estimate.samples}: the samples would take about {format_bytes(estimate.total_bytes)} "
        f"({format_bytes(estimate.per_sample_bytes)} per sample, estimated low from measured sample sizes), and "
        f"the disk has {format_bytes(estimate.free_bytes or 0)} free (room for about {room} samples); generate "
        f"fewer samples, free space or choose another --out (export.write_* options make smaller samples)"
    )


#: Largest projector pattern side (the camera's own bound in :class:`synth.rig.geometry.CameraConfig`).
MAX_PATTERN_PX = 16384


def check_sizes(cfg) -> None:
    """Bounds the stage configs do not enforce themselves, checked before anything is built:
    the projector pattern's size and cell (``np.repeat`` by ``cell_px`` allocates
    ``(H/cell * cell)^2``)."""
    pat = cfg.pattern
    for key in ("width_px", "height_px"):
        v = getattr(pat, key)
        if v > MAX_PATTERN_PX:
            raise ConfigError(f"pattern.{key}={v}: larger than the limit of {MAX_PATTERN_PX} px")
    if pat.cell_px > max(pat.width_px, pat.height_px):
        raise ConfigError(f"pattern.cell_px={pat.cell_px}: larger than the pattern itself "
                          f"({pat.width_px}x{pat.height_px} px)")


# --------------------------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------------------------

_TABLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def confine_path(base: str | Path, relative: str | os.PathLike, key: str) -> Path:
    """``base / relative``, refusing anything that would land outside ``base``.

    Config fields that are paths (a mesh folder, ...) are relative to a base folder (the config's
    folder or ``--out``). Absolute paths, ``..`` components and symlinks that resolve outside
    ``base`` are refused with a :class:`ConfigError` naming ``key``.

    >>> confine_path("/data/out", "meshes/a.ply", "scene.mesh_dir").as_posix()
    '/data/out/meshes/a.ply'
    """
    text = os.fspath(relative)
    if not isinstance(text, str) or not text or "\x00" in text:
        raise ConfigError(f"{key}: {text!r} is not a usable relative path")
    pure = PurePosixPath(text.replace("\\", "/"))
    if pure.is_absolute() or re.match(r"^[A-Za-z]:", text) or text.startswith("~"):
        raise ConfigError(f"{key}: {text!r} is absolute; give a path relative to {os.fspath(base)!r}")
    if ".." in pure.parts:
        raise ConfigError(f"{key}: {text!r} contains '..'; paths may not leave {os.fspath(base)!r}")
    base_p = Path(base)
    target = base_p / Path(*pure.parts)
    real_base = os.path.realpath(base_p)
    real_target = os.path.realpath(target)
    if os.path.commonpath([real_base, real_target]) != real_base:
        raise ConfigError(f"{key}: {text!r} resolves to {real_target!r}, outside {real_base!r} (a symlink?)")
    return target


def check_table_name(name: str, key: str) -> str:
    """A spectral table is named by its file stem (``spectra/<name>.csv``), never by a path."""
    if not isinstance(name, str) or not _TABLE_NAME.match(name) or ".." in name:
        raise ConfigError(f"{key}: {name!r} is not a table name (a file stem in spectra/, no path or '..')")
    return name


# --------------------------------------------------------------------------------------------
# Mesh files
# --------------------------------------------------------------------------------------------

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")


class MeshFileError(ConfigError):
    """A user mesh file is too large, malformed or of an unsupported kind."""


def _declared_faces(path: Path, size: int) -> int | None:
    """Face count from the header (PLY, binary STL, OFF) or a line scan (OBJ), without parsing
    the geometry; None where the format does not say."""
    suffix = path.suffix.lower()
    with open(path, "rb") as f:
        head = f.read(min(size, 64 * 1024))
        if suffix == ".ply":
            if not head.startswith(b"ply"):
                raise MeshFileError(f"{path}: not a PLY file (no 'ply' magic)")
            end = head.find(b"end_header")
            if end < 0:
                raise MeshFileError(f"{path}: PLY header has no end_header in its first 64 KiB")
            m = re.search(rb"element\s+face\s+(\d+)", head[:end])
            return int(m.group(1)) if m else 0
        if suffix == ".stl":
            if size >= 84 and not head[:80].lstrip().lower().startswith(b"solid"):
                n = int.from_bytes(head[80:84], "little")
                if 84 + 50 * n != size:
                    raise MeshFileError(f"{path}: binary STL declares {n} faces but its size is {size} bytes "
                                        f"(expected {84 + 50 * n})")
                return n
            return None
        if suffix == ".off":
            lines = [ln for ln in head.splitlines() if ln.strip() and not ln.startswith(b"#")]
            if len(lines) >= 2 and lines[0].strip().upper().startswith(b"OFF"):
                counts = (lines[0][3:].split() or lines[1].split())
                try:
                    return int(counts[1])
                except (IndexError, ValueError):
                    raise MeshFileError(f"{path}: OFF header has no vertex/face counts") from None
            raise MeshFileError(f"{path}: not an OFF file")
        if suffix == ".obj":
            f.seek(0)
            return sum(1 for line in f if line.startswith(b"f "))
    return None


def check_mesh_file(path: str | Path, max_bytes: int = MAX_MESH_BYTES, max_faces: int = MAX_MESH_FACES):
    """Load a user mesh file with trimesh, refusing huge or malformed ones.

    Checks, cheapest first: the suffix, the file size (``max_bytes``), the face count its header
    declares (``max_faces``, before parsing), then trimesh's parse, a non-empty triangle mesh,
    the real face count, and finite vertices.

    Returns
    -------
    trimesh.Trimesh
        The loaded mesh (one mesh; scenes are concatenated).

    Raises
    ------
    MeshFileError
        Naming the file and what is wrong.
    """
    p = Path(path)
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshFileError(f"{p}: unsupported mesh suffix {p.suffix!r}; use one of {list(MESH_SUFFIXES)}")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise MeshFileError(f"{p}: cannot read mesh file: {exc.strerror}") from None
    if not p.is_file():
        raise MeshFileError(f"{p}: not a regular file")
    if size == 0:
        raise MeshFileError(f"{p}: empty mesh file")
    if size > max_bytes:
        raise MeshFileError(f"{p}: {format_bytes(size)} is larger than the {format_bytes(max_bytes)} limit for mesh files")
    declared = _declared_faces(p, size)
    if declared is not None and declared > max_faces:
        raise MeshFileError(f"{p}: declares {declared} faces, more than the limit of {max_faces}")
    import numpy as np
    import trimesh

    try:
        loaded = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - every parser failure is a malformed file to the user
        raise MeshFileError(f"{p}: malformed mesh file ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshFileError(f"{p}: holds no triangle mesh (got {type(loaded).__name__})")
    n_faces = len(loaded.faces)
    if n_faces == 0 or len(loaded.vertices) == 0:
        raise MeshFileError(f"{p}: mesh has no faces")
    if n_faces > max_faces:
        raise MeshFileError(f"{p}: {n_faces} faces, more than the limit of {max_faces}")
    if not np.all(np.isfinite(loaded.vertices)):
        raise MeshFileError(f"{p}: mesh has non-finite vertex coordinates")
    if loaded.faces.min() < 0 or loaded.faces.max() >= len(loaded.vertices):
        raise MeshFileError(f"{p}: face indices out of range")
    return loaded


"""Helpers shared by the end-to-end tests (imported as ``from synthtest import ...``)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]

#: A 96x60 render with the cheapest settings the samplers accept: real Mitsuba, seconds a pair. The
#: camera is the 96x60 big-pixel sensor (``mosaic_pitch: binned``): the default native pitch would
#: develop each image on the 1920x1200 sensor (tests/test_native_pitch.py and the CLI test of
#: tests/test_defocus_layers.py cover it).
TINY_RENDER = {
    "rig": {"resolution_scale": 0.05},
    "render": {"projector_spp": 4, "ambient_spp": 4, "projector_max_depth": 2, "ambient_max_depth": 2},
    "camera": {"sensor": {"mosaic_pitch": "binned"}},
}


def tiny_config(path: Path, seed: int, **sections) -> Path:
    """Write the tiny config (plus extra sections) as YAML at ``path``."""
    path.write_text(yaml.safe_dump({"seed": seed, **TINY_RENDER, **sections}))
    return path


def run_synth(*args: str, check: bool = True, env_extra: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``python -m synth.cli ARGS`` in a subprocess (this checkout first on the path)."""
    env = {**os.environ, **(env_extra or {})}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)
    r = subprocess.run([sys.executable, "-m", "synth.cli", *args], capture_output=True, text=True, env=env,
                       timeout=timeout, check=False)
    if check and r.returncode != 0:
        raise AssertionError(f"synth {' '.join(args)} -> {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


#: generous bound for one wait on a subprocess: only there so that a broken run cannot hang the
#: suite; nothing is asserted about how long anything takes
HANG_TIMEOUT_S = 600.0


def start_paused_generate(args: list[str], pause_dir: Path) -> subprocess.Popen:
    """``synth generate ARGS`` in its own process group (so its pool workers can be killed with
    it), with the test hook that stops every sample after its files are written into its
    ``.tmp-`` folder and before the rename (``SYNTH_TEST_PAUSE_BEFORE_RENAME``)."""
    pause_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "SYNTH_TEST_PAUSE_BEFORE_RENAME": str(pause_dir)}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)
    return subprocess.Popen([sys.executable, "-m", "synth.cli", "generate", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                            preexec_fn=_sigint_as_in_a_terminal)


def _sigint_as_in_a_terminal() -> None:
    """In the child before exec: SIGINT back to its default. A test suite started in the
    background by a non-interactive shell (``pytest &``, ``nohup``) inherits SIGINT ignored,
    and Python then never turns a Ctrl-C into KeyboardInterrupt; a user's terminal delivers it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@contextlib.contextmanager
def paused_generate(args: list[str], pause_dir: Path):
    """:func:`start_paused_generate` as a context: the process group is killed on the way out
    whatever happens, so a failing test never leaves a paused run behind (it would wait for its
    ``release`` forever)."""
    proc = start_paused_generate(args, pause_dir)
    try:
        yield proc
    finally:
        kill_group(proc)


def wait_paused(proc: subprocess.Popen, pause_dir: Path, count: int) -> dict[str, Path]:
    """Wait until ``count`` samples are paused before their rename; returns {sample name: its
    temporary folder}. The hook writes ``paused-NNNNNN-<pid>`` (holding the folder's path) once
    the folder is complete, then waits for ``release``, which these tests never create."""
    deadline = time.monotonic() + HANG_TIMEOUT_S
    while True:
        paused = sorted(pause_dir.glob("paused-*"))
        if len(paused) >= count:
            return {p.name.split("-")[1]: Path(p.read_text(encoding="utf-8")) for p in paused}
        if proc.poll() is not None:
            raise AssertionError(f"generate ended (rc {proc.returncode}) before {count} samples paused:\n{proc.stderr.read()}")
        if time.monotonic() > deadline:
            kill_group(proc)
            raise AssertionError(f"no {count} paused samples after {HANG_TIMEOUT_S} s (hang guard)")
        time.sleep(0.05)


def kill_group(proc: subprocess.Popen) -> None:
    """kill -9 the process group of ``proc`` (the CLI and any pool workers) and reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=HANG_TIMEOUT_S)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # pool workers are reparented: wait until they are gone
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        except PermissionError:  # pragma: no cover - a recycled group id
            return
        time.sleep(0.05)


def crosstalk_matrix(spectra, power_w):
    """M[c, k] = P_k·∫ SPD_k(λ)·QE_c(λ)·λ dλ: camera channel c's response to projector primary k at
    full drive (up to a common factor); ``M⁻¹`` of a projector pass gives the primaries' light."""
    import numpy as np

    wl = spectra.wavelength_nm
    m = np.trapezoid(spectra.camera_qe[:, :, None] * spectra.projector_spd[:, None, :] * wl[:, None, None], wl, axis=0)
    return m * np.asarray(power_w, dtype=np.float64)[None, :]


def decode_phase(rgb):
    """Three-step decode of (R, G, B) = a + b·cos(φ + 2π/3, φ, φ − 2π/3), radians."""
    import math

    import numpy as np

    r, g, b = (rgb[..., i] for i in range(3))
    return np.arctan2(math.sqrt(3.0) * (b - r), 2.0 * g - r - b)


def wrapped(x):
    import numpy as np

    return np.angle(np.exp(1j * np.asarray(x)))


def dlp_gains_reference(segments, frame_rate_hz: float, cycles_per_frame: int, exposure_s: float,
                        start_phase: float):
    """The gain of each primary (R, G, B) of a DLP colour sequence, from a timeline: the colour
    cycles laid end to end from t = 0 (``1 / (frame_rate_hz · cycles_per_frame)`` s each, the
    ``segments`` (primary, fraction) in order inside each), the exposure ``[t0, t0 + T]`` with
    ``t0 = start_phase / frame_rate_hz`` (a fraction of a *frame*), and each primary's on-time
    summed segment by segment as the overlap of two intervals. The gain is that on-time over the
    on-time of the average exposure of the same length, ``duty_k · T``. Written independently of
    :mod:`synth.rig.projector` (no cumulative-sum or divmod arithmetic) to check it."""
    import math

    import numpy as np

    order = ("R", "G", "B")
    cycle = 1.0 / (frame_rate_hz * cycles_per_frame)
    t0 = start_phase / frame_rate_hz
    t1 = t0 + exposure_s
    on = np.zeros(3)
    duty = np.zeros(3)
    for p, f in segments:
        duty[order.index(p)] += f
    for n in range(int(math.floor(t0 / cycle)) - 1, int(math.ceil(t1 / cycle)) + 1):
        start = n * cycle
        for p, f in segments:
            end = start + f * cycle
            on[order.index(p)] += max(0.0, min(end, t1) - max(start, t0))
            start = end
    return on / (duty * exposure_s)

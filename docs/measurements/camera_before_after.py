"""Issue 20's before/after figures, written to docs/:

* ``camera_checker_edge.png``: two equal-mean checker planes, a blurred foreground (CoC 8 px)
  over a sharp background (:func:`synth.bench.optics.checker_edge_images`): the pinhole image,
  round two's depth defocus (``scatter``), this round's (``layered``) and the exact thin lens,
  with their column-mean profiles;
* ``camera_default_sample.png``: the left image of the first sample of ``default.yaml`` seed 7,
  developed as round two did (big-pixel mosaic, scatter defocus, 99th-percentile metering, no
  auto gain) and as this round does (the defaults), from the same stored passes.

Reproduce::

    synth generate --config render_configs/default.yaml --num 1 --seed 7 --out /tmp/fig/ds
    synth sweep /tmp/fig/ds --set sensor.mosaic_pitch=binned --set camera.optics.depth_defocus=scatter \\
        --set sensor.auto_exposure_metering=percentile --set sensor.auto_gain_max=1 --out /tmp/fig/before
    PYTHONPATH=. python docs/measurements/camera_before_after.py /tmp/fig/ds /tmp/fig/before/v000
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from synth.bench.optics import checker_edge_images  # noqa: E402

DOCS = Path(__file__).resolve().parents[1]


def checker_edge(out: Path) -> None:
    pin, ref, res = checker_edge_images(8.0, 0.0, checker=True)
    panels = [("pinhole", pin), ("round two: scatter", res["scatter"]), ("this round: layered", res["layered"]),
              ("thin lens (exact)", ref)]
    fig, axes = plt.subplots(2, 4, figsize=(14, 5.2), gridspec_kw={"height_ratios": [1, 1]})
    for ax, (name, img) in zip(axes[0], panels):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1.2, interpolation="nearest")
        ax.set_title(name)
        ax.axis("off")
    prof_ref = ref.mean(axis=0)
    for ax, (name, img) in zip(axes[1], panels):
        ax.plot(img.mean(axis=0) / prof_ref - 1.0)
        ax.axvline(56, color="k", lw=0.5)
        ax.set_ylim(-0.5, 0.5)
        ax.set_title(f"{name}: column mean / thin lens - 1", fontsize=8)
    fig.suptitle("Blurred foreground (CoC 8 px) over a sharp background, equal-mean checkers")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def _left(sample: Path) -> tuple[np.ndarray, str]:
    im = cv2.imread(str(sample / "im0.png"), cv2.IMREAD_UNCHANGED)[..., ::-1]
    meta = json.loads((sample / "meta.json").read_text())
    s = meta["cameras"][0]["sensor"]
    u = s.get("usability", {})
    return im, (f"exposure {1e3 * s['exposure_s_used']:.1f} ms, gain x{s['auto_exposure'].get('gain_factor', 1.0):.2f}, "
                f"median lit {u.get('median_level', float('nan')):.2f}, saturated {100 * u.get('saturated_fraction', float('nan')):.2f} %")


def default_sample(after_ds: Path, before_ds: Path, out: Path) -> None:
    a, ta = _left(after_ds / "samples" / "000000")
    b, tb = _left(before_ds / "samples" / "000000")
    h, w, _ = a.shape
    crop = (slice(int(0.12 * h), int(0.55 * h)), slice(int(0.6 * w), int(0.95 * w)))  # the near objects
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    for row, (name, img, text) in enumerate((("round two (binned mosaic, scatter, 99th percentile)", b, tb),
                                             ("this round (native pitch, layered, lit median)", a, ta))):
        axes[row, 0].imshow(img)
        axes[row, 0].set_title(f"{name}\n{text}", fontsize=8)
        axes[row, 1].imshow(img[crop], interpolation="nearest")
        axes[row, 1].set_title("crop: the near objects", fontsize=8)
        for ax in axes[row]:
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def main(argv: list[str]) -> int:
    checker_edge(DOCS / "camera_checker_edge.png")
    if len(argv) == 2:
        default_sample(Path(argv[0]), Path(argv[1]), DOCS / "camera_default_sample.png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

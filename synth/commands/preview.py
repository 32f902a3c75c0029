"""``synth preview DATASET|SAMPLE``: contact sheets and a static HTML gallery to look at the data."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "preview",
        help="contact sheets (images, PPN phase, disparity, masks) and an index.html gallery of a dataset",
        description=(
            "One contact sheet per sample (NNNNNN.png): the left and right image, the PPN phase in a cyclic "
            "colour map, the disparity in colour with a scale bar in pixels, and the nocc / lit masks, under "
            "a line with the disparity range, the GT check, the exposure and the ambient/projector ratio. "
            "For a dataset (a sweep variant is one) also index.html: thumbnails and those figures per "
            "sample, relative links only, opens from disk in any browser. A sweep folder gets a gallery per "
            "variant; an interrupted sweep is shown with what it holds and says what is missing. The output folder "
            "appears when complete; an earlier preview there is replaced, nothing else is: --out must be new, "
            "empty or an earlier preview, and outside the dataset unless it is the dataset's preview folder."
        ),
        epilog="example: synth preview out/demo && xdg-open out/demo/preview/index.html",
    )
    p.add_argument("path", metavar="DATASET|SAMPLE", type=Path,
                   help="a dataset folder, a sweep folder (sweep.json) or one sample folder (samples/NNNNNN)")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="output folder (default: DATASET/preview; for a sample of a dataset, that same folder)")
    return p


def run(args: argparse.Namespace) -> int:
    from synth.dataset.preview import write_preview

    import sys

    kind, out, n, incomplete = write_preview(args.path, args.out)
    where = out / "index.html" if kind != "sample" else out / f"{args.path.name}.png"
    print(f"wrote {n} contact sheet(s) of {kind} {args.path} into {out}; open {where}")
    if incomplete:
        print(f"synth preview: warning: {args.path}: {incomplete}", file=sys.stderr)
    return 0

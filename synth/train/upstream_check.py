"""Run IGEV's and RAFT-Stereo's real ``SceneFlowDatasets`` on a ``synth export`` tree.

Their code is not part of this repository: it is read from a local git mirror of each project
(``--mirror DIR`` holding ``gangweiX+IGEV/repo`` and ``princeton-vl+RAFT-Stereo/repo``, bare git
directories), extracted into a temporary folder and run in a subprocess with stand-ins for the
imports their loader does not use without augmentation (imageio, skimage, torchvision).

    python -m synth.train.upstream_check DATASET --mirror /path/to/mirrors

It exports DATASET with ``synth export --layout sceneflow`` and prints, per project, how many
pairs their loader found and the first disparity value as they read it (RAFT-Stereo stores
``flow = -disp``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

REFERENCES = {  # mirror name -> (sub-folder of the loader, export root the loader expects, sign)
    "gangweiX+IGEV": ("IGEV-Stereo", "FlyingThings3D", 1.0),
    "princeton-vl+RAFT-Stereo": ("", "", -1.0),
}
LOADER_FILES = ("core/__init__.py", "core/stereo_datasets.py", "core/utils/__init__.py",
                "core/utils/frame_utils.py", "core/utils/augmentor.py")

_RUNNER = textwrap.dedent(
    """
    import importlib, json, sys, types
    for mod, attrs in {"imageio": [], "skimage": ["color", "io"],
                       "torchvision": [], "torchvision.transforms": ["ColorJitter", "functional", "Compose"]}.items():
        try:
            importlib.import_module(mod)
        except ImportError:  # unused with aug_params=None: a stand-in keeps their imports working
            m = sys.modules[mod] = types.ModuleType(mod)
            for a in attrs:
                setattr(m, a, types.SimpleNamespace())
    sys.modules.setdefault("torchvision", types.ModuleType("torchvision")).transforms = sys.modules["torchvision.transforms"]
    sys.path.insert(0, sys.argv[1])
    from core.stereo_datasets import SceneFlowDatasets
    out = {}
    for split, test in (("TRAIN", False), ("TEST", True)):
        ds = SceneFlowDatasets(None, root=sys.argv[2], dstype="frames_finalpass", things_test=test)
        paths, img1, img2, flow, valid = ds[0]
        out[split] = {"n": len(ds), "disparity": ds.disparity_list[:3], "img": list(img1.shape),
                      "flow": list(flow.shape), "valid_fraction": float(valid.mean()),
                      "flow_first_valid": float(flow[0][valid > 0.5][0])}
    print(json.dumps(out))  # not written anywhere: read back by run_reference_loader
    """
)


def run_reference_loader(git_dir: Path, sub: str, export_root: Path) -> dict:
    """Extract the loader of one project from its git mirror and run it on ``export_root``."""
    with tempfile.TemporaryDirectory(prefix="synth-upstream-") as tmp:
        code = Path(tmp)
        prefix = f"{sub}/" if sub else ""
        for f in LOADER_FILES:
            text = subprocess.run(["git", f"--git-dir={git_dir}", "show", f"HEAD:{prefix}{f}"],
                                  capture_output=True, check=True).stdout
            (code / f).parent.mkdir(parents=True, exist_ok=True)
            (code / f).write_bytes(text)
        res = subprocess.run([sys.executable, "-c", _RUNNER, str(code), str(export_root)],
                             capture_output=True, text=True, timeout=300, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"their loader failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.train.upstream_check", description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", type=Path)
    p.add_argument("--mirror", type=Path, required=True, help="folder holding <owner>+<name>/repo git mirrors")
    args = p.parse_args(argv)
    from synth.train.export import export_sceneflow

    with tempfile.TemporaryDirectory(prefix="synth-sf-") as tmp:
        out = Path(tmp) / "sf"
        export_sceneflow(args.dataset, out)
        for name, (sub, root, sign) in REFERENCES.items():
            git_dir = args.mirror / name / "repo"
            if not git_dir.is_dir():
                print(f"{name}: no mirror at {git_dir}")
                continue
            from synth.io.text import json_text

            got = run_reference_loader(git_dir, sub, out / root if root else out)
            print(f"{name}: {json_text(got, indent=None)} (disparity sign as stored by them: {sign:+.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``synth fit``: fit the simulator to a real rig from a few captures (issue 23).

* ``synth fit protocol --out DIR [--config C]``: the capture protocol (projector images, a
  printable slanted-edge card, the ``captures.yaml`` template, what to photograph);
* ``synth fit simulate --config C --seed S --out DIR``: a "true" rig drawn from the seed, the
  whole protocol rendered through the pipeline, ``captures.yaml``, the frames and ``truth.yaml``;
* ``synth fit DIR --out FIT [--config C]``: ``fitted.yaml`` (a config overlay for
  ``synth generate --set-file``), ``fit.json``, ``report.md`` with plots, and the closure.

See ``docs/fit_protocol.md``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

MODES = ("protocol", "simulate")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "fit",
        help="fit the simulator's device parameters to a rig from a few captures (protocol, simulate, fit)",
        description=(
            "Three uses. `synth fit protocol --out DIR`: the capture protocol for a real rig (projector images, "
            "a printable slanted-edge card, a captures.yaml template; docs/fit_protocol.md explains it). "
            "`synth fit simulate --config C --seed S --out DIR`: a 'true' rig drawn within plausible ranges, the "
            "whole protocol rendered through the pipeline, written as a camera gives it with truth.yaml. "
            "`synth fit DIR --out FIT`: fit the sensor (EMVA 1288), crosstalk, projector response, vignetting, "
            "camera and projector focus from DIR/captures.yaml; writes FIT/fitted.yaml (use it as "
            "`synth generate --config C --set-file FIT/fitted.yaml`), fit.json, report.md, and the closure "
            "(the protocol simulated again with the fitted values)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("what", metavar="protocol|simulate|DIR",
                   help="'protocol', 'simulate', or a folder with captures.yaml to fit (write ./protocol for a "
                        "folder of that name)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder (must not exist or be empty)")
    p.add_argument("--config", metavar="YAML", type=Path, default=None,
                   help="the simulator's config (default: DIR/config.yaml when fitting a folder that has one, else the "
                        "built-in defaults = render_configs/default.yaml)")
    p.add_argument("--seed", metavar="S", type=int, default=None,
                   help="simulate: the seed of the drawn rig and of every render and noise (default 0); fit: the "
                        "closure's seed (default 1)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a config value (repeatable)")
    p.add_argument("--no-closure", action="store_true", help="fit only: skip the closure simulation")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _resolved(p: Path) -> Path:
    return Path(os.path.abspath(p))


def check_out(out: Path, inputs: list[Path]) -> None:
    """An --out that equals, contains or lies inside an input is refused."""
    from synth.errors import ConfigError

    o = _resolved(out)
    for i in inputs:
        r = _resolved(i)
        if o == r or r.is_relative_to(o) or o.is_relative_to(r):
            raise ConfigError(f"--out {out}: equals, contains or lies inside the input {i}; choose another folder")


def _say(args: argparse.Namespace):
    t0 = time.perf_counter()

    def say(text: str) -> None:
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:6.1f} s] {text}", flush=True)

    return say


def run(args: argparse.Namespace) -> int:
    if args.what == "protocol":
        return run_protocol(args)
    if args.what == "simulate":
        return run_simulate(args)
    return run_fit(args)


def run_protocol(args: argparse.Namespace) -> int:
    from synth.config import load_config
    from synth.fit.captures import write_captures
    from synth.fit.protocol import default_protocol, write_displays
    from synth.fit.simulate import protocol_for_simulation
    from synth.io.atomic import atomic_output_dir

    cfg = load_config(args.config, args.overrides)
    check_out(args.out, [args.config] if args.config else [])
    settings = default_protocol(cfg)
    template = protocol_for_simulation(cfg, settings)
    with atomic_output_dir(args.out, "--out") as tmp:
        write_captures(tmp / "captures.yaml", template)
        files = write_displays(tmp / "displays", settings, cfg.pattern.width_px, cfg.pattern.height_px)
        (tmp / "protocol.md").write_text(protocol_summary(template, settings), encoding="utf-8")
    print(f"wrote {args.out}: captures.yaml ({len(template.captures)} frames to take), {len(files)} images in "
          f"displays/, protocol.md; the steps: docs/fit_protocol.md")
    return 0


def protocol_summary(template, settings) -> str:
    from collections import Counter

    counts = Counter(c.kind for c in template.captures)
    lines = ["# Capture protocol", "",
             f"Camera frames of {template.width_px}x{template.height_px} px (raw Bayer {template.bayer_pattern}, "
             f"{template.bit_depth} bit), projector images of {template.projector_width_px}x"
             f"{template.projector_height_px} px in displays/.", "",
             f"Depths of the slanted edge and the fringe plane: {', '.join(f'{z:g}' for z in settings.depths_m)} m; "
             f"the photon transfer and the response at {settings.reference_depth_m:g} m.", "",
             "Projector-lit exposures: whole multiples of the colour cycle"
             + (f" ({template.colour_cycle_s * 1e3:.3f} ms)." if template.colour_cycle_s else "."), "",
             "| kind | frames |", "|---|---|"]
    lines += [f"| {k} | {n} |" for k, n in counts.items()]
    lines += ["", "Fill in `raw` (the frame's PNG, relative to captures.yaml) and `exposure_s` of every entry, and the "
              "display and drive of the edge frames; then run `synth fit THIS_FOLDER --out FIT`.",
              "Step by step: docs/fit_protocol.md of the synth repository."]
    return "\n".join(lines) + "\n"


def run_simulate(args: argparse.Namespace) -> int:
    from synth.config import config_to_dict, load_config, save_config
    from synth.fit.captures import write_captures
    from synth.fit.parameters import draw_truth
    from synth.fit.protocol import default_protocol, display_images
    from synth.fit.report import overlay_yaml
    from synth.fit.simulate import apply_overlay, protocol_for_simulation, simulate_protocol
    from synth.io.atomic import atomic_output_dir
    from synth.io.png import write_png_u8, write_png_u16
    from synth.io.text import write_json

    say = _say(args)
    cfg = load_config(args.config, args.overrides)
    check_out(args.out, [args.config] if args.config else [])
    seed = 0 if args.seed is None else int(args.seed)
    truth = draw_truth(cfg, seed)
    true_cfg = apply_overlay(cfg, truth)
    settings = default_protocol(cfg)
    template = protocol_for_simulation(cfg, settings)
    with atomic_output_dir(args.out, "--out") as tmp:
        caps, frames, info = simulate_protocol(true_cfg, template, seed, choose_settings=True, progress=say)
        say(f"renders done ({info.renders} renders, {info.render_s:.0f} s); developing {len(caps.captures)} frames")
        (tmp / "raw").mkdir()
        (tmp / "rgb").mkdir()
        out_caps = []
        for f in frames:
            c = f.capture
            write_png_u16(tmp / "raw" / f"{c.name}.png", f.raw)
            upd = {"raw": f"raw/{c.name}.png"}
            if f.rgb is not None:
                write_png_u8(tmp / "rgb" / f"{c.name}.png", f.rgb)
                upd["rgb"] = f"rgb/{c.name}.png"
            out_caps.append(c.model_copy(update=upd))
        caps = caps.model_copy(update={"captures": out_caps})
        write_captures(tmp / "captures.yaml", caps)
        used = {c.display for c in out_caps if c.display}
        disp = tmp / "displays"
        disp.mkdir()
        for name, img in display_images(settings, cfg.pattern.width_px, cfg.pattern.height_px).items():
            if name in used:
                write_png_u8(disp / name, img)
        (tmp / "truth.yaml").write_text(overlay_yaml(truth, [
            f"synth fit simulate: the drawn 'true' rig (seed {seed}) as a config overlay over config.yaml",
            "compare with a fit's fitted.yaml (synth fit reads this file and reports the round trip)"]), encoding="utf-8")
        save_config(cfg, tmp / "config.yaml")
        write_json(tmp / "simulate.json", {"seed": seed, "config": str(args.config) if args.config else "<defaults>",
                                           "truth": truth, "reference_depth_m": info.reference_depth_m,
                                           "notes": info.notes,
                                           "timing_s": {"render_s": info.render_s, "optics_s": info.optics_s,
                                                        "sensor_isp_s": info.sensor_s, "total_s": info.total_s},
                                           "renders": info.renders, "resolved_config": config_to_dict(cfg)})
    print(f"wrote {args.out}: {len(caps.captures)} captures (raw/, rgb/), captures.yaml, truth.yaml, config.yaml "
          f"({info.renders} renders, {info.total_s:.0f} s: render {info.render_s:.0f} s, optics {info.optics_s:.0f} s, "
          f"sensor+ISP {info.sensor_s:.0f} s)")
    return 0


def run_fit(args: argparse.Namespace) -> int:
    from synth.config import load_config
    from synth.errors import InputFileError
    from synth.fit.captures import load_captures
    from synth.fit.engine import closure, fit_captures
    from synth.fit.report import write_fit_outputs
    from synth.io.atomic import atomic_output_dir
    from synth.io.text import read_yaml_file

    say = _say(args)
    folder = Path(args.what)
    if not folder.exists():
        raise InputFileError(f"{folder}: no such folder (expected 'protocol', 'simulate' or a folder with captures.yaml)")
    if not folder.is_dir():
        raise InputFileError(f"{folder}: is a file, expected 'protocol', 'simulate' or a folder with captures.yaml")
    config_path = args.config
    if config_path is None and (folder / "config.yaml").is_file():
        config_path = folder / "config.yaml"
    cfg = load_config(config_path, args.overrides)
    check_out(args.out, [folder] + ([args.config] if args.config else []))
    cs = load_captures(folder)
    t0 = time.perf_counter()
    outcome = fit_captures(cs, cfg, progress=say)
    t_fit = time.perf_counter() - t0
    truth = None
    if (folder / "truth.yaml").is_file():
        data = read_yaml_file(folder / "truth.yaml", "truth.yaml")
        truth = data if isinstance(data, dict) else None
    clos = None
    if not args.no_closure:
        say("closure: simulating the protocol with the fitted parameters")
        clos = closure(cs, cfg, outcome, 1 if args.seed is None else int(args.seed), progress=say)
    meta = {"captures": str(folder), "config": str(config_path) if config_path else "<defaults>",
            "n_captures": len(cs.spec.captures), "width_px": cs.spec.width_px, "height_px": cs.spec.height_px,
            "timing_s": {"fit": t_fit, **({"closure": clos["_cost"]["total_s"]} if clos else {})}}
    with atomic_output_dir(args.out, "--out") as tmp:
        data = write_fit_outputs(tmp, outcome, meta, clos, truth)
    print(f"wrote {args.out}: fitted.yaml ({len(outcome.overlay)} keys), fit.json, report.md; "
          f"{len(data['left_out'])} parameters not fitted" + (f" ({', '.join(sorted(data['left_out']))})"
                                                            if data["left_out"] else ""))
    if data.get("round_trip"):
        bad = [k for k, r in data["round_trip"].items() if r["fitted"] and r["met"] is False]
        print("round trip against truth.yaml: " + ("every fitted parameter within its target" if not bad else
                                                   "outside the target: " + ", ".join(bad)))
    return 0

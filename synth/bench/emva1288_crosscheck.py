"""Cross-check of ``synth fit``'s sensor block with the EMVA 1288 reference implementation
(the ``emva1288`` package).

emva1288 needs numpy<2, so it is never a dependency of synth: run this file alone in a venv of
its own (it imports nothing of synth)::

    python3 -m venv /tmp/emva && /tmp/emva/bin/pip install "numpy<2" emva1288 pyyaml
    /tmp/emva/bin/python synth/bench/emva1288_crosscheck.py CAPTURES_DIR [FIT_DIR]

It feeds one Bayer plane (G1) of the central half of the dark, photon-transfer and grey-stack
frames of a ``captures.yaml`` folder to emva1288 as a monochrome camera and prints its K, σ_d,
DSNU and PRNU beside ``FIT_DIR/fit.json``'s and ``truth.yaml``'s.
"""
import json
import sys
from pathlib import Path


def main(folder, fit=None):
    import numpy as np
    import yaml
    from emva1288.process import Data1288, Results1288
    from emva1288.process.routines import get_int_imgs
    from PIL import Image

    folder = Path(folder)
    spec = yaml.safe_load((folder / "captures.yaml").read_text())
    h, w = spec["height_px"], spec["width_px"]
    y0, x0 = (h // 4) // 2 * 2, (w // 4) // 2 * 2
    y1, x1 = (3 * h // 4) // 2 * 2, (3 * w // 4) // 2 * 2

    def plane(c):
        img = np.asarray(Image.open(folder / c["raw"])).astype(np.int64)
        return img[y0:y1, x0:x1][0::2, 1::2]  # G1 of RGGB

    caps = spec["captures"]
    darks = [c for c in caps if c["kind"] == "dark" and c.get("group") == "reference"]
    t = darks[0]["exposure_s"]
    temporal = {t: {0.0: get_int_imgs([plane(darks[0]), plane(darks[1])])}}
    levels = sorted({c["level"] for c in caps if c["kind"] == "ptc"})
    for lv in levels[1:]:
        pair = [plane(c) for c in caps if c["kind"] == "ptc" and c["level"] == lv]
        u_p = float(np.mean(pair[0]))  # a stand-in photon count (only its order is used for K, σ_d)
        d = get_int_imgs(pair)
        temporal[t][u_p] = {"sum": np.sum(d["sum"]), "pvar": np.sum(d["pvar"]), "dmean": d["dmean"]}
    temporal[t][0.0] = {k: (np.sum(v) if k in ("sum", "pvar") else v) for k, v in temporal[t][0.0].items()}
    prnu = [plane(c) for c in caps if c["kind"] == "prnu"]
    spatial = {t: {0.0: get_int_imgs([plane(c) for c in darks]), float(np.mean(prnu[0])): get_int_imgs(prnu)}}
    shape = plane(darks[0]).shape
    data = Data1288({"height": shape[0], "width": shape[1], "temporal": temporal, "spatial": spatial})
    r = Results1288(data.data, pixel_area=1.0, index_u_ysat=None)
    out = {"K": float(r.K), "sigma_d_e": float(r.sigma_d), "sigma_y_dark_dn": float(r.sigma_y_dark),
           "DSNU1288_e": float(r.DSNU1288), "DSNU1288_pixel_e": float(r.DSNU1288_pixel),
           "DSNU1288_row_e": float(r.DSNU1288_row), "DSNU1288_col_e": float(r.DSNU1288_col),
           "PRNU1288_pct": float(r.PRNU1288), "PRNU1288_pixel_pct": float(r.PRNU1288_pixel)}
    truth = yaml.safe_load((folder / "truth.yaml").read_text()) if (folder / "truth.yaml").is_file() else {}
    mine = {}
    if fit:
        est = json.loads((Path(fit) / "fit.json").read_text())["estimates"]
        mine = {k: est[k]["value"] for k in est if k.startswith("camera.sensor.") and est[k]["fitted"]}
    print(json.dumps({"emva1288 (G1 plane)": out, "synth fit": mine,
                      "truth": {k: v for k, v in truth.items() if k.startswith("camera.sensor.")}}, indent=1))


if __name__ == "__main__":
    main(*sys.argv[1:])

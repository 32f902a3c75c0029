"""The paper's five orderings of its Table 1 (§4.3), tested on per-image target scores.

Each ordering is a directional claim on the target EPE (lower is better) between rows of the
table, a row being (training run, target input). It is tested one-sided in the paper's direction
with the crossed bootstrap of :mod:`synth.studies.domain_gap.statistics` (rows of one run on two
inputs are paired by replicate), the five p-values are Holm-corrected as one family, and so are
the five reverse tests:

``holds``         the Holm-adjusted p of the claim is below α
``fails``         the Holm-adjusted p of the reverse claim is below α (resolved against the paper)
``not resolved``  neither; the report then gives the MDE and the design that would resolve it
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from synth.studies.domain_gap.statistics import Status, StatsSettings, compare_arms, holm

Row = tuple[str, str]


@dataclass(frozen=True)
class Claim:
    """One ordering: ``less`` (a beats b), ``best`` (a beats every other table row) or ``worst``
    (a is worse than every other table row); ``a``, ``b`` are (run, target input)."""

    text: str
    kind: Literal["less", "best", "worst"]
    a: Row
    b: Row | None = None


#: The paper's orderings of its Table 1 (the five the study checks).
CLAIMS: tuple[Claim, ...] = (
    Claim("Speckle+PPN on target PPN is the best of the six", "best", ("speckle_ppn", "ppn")),
    Claim("SceneFlow+PPN beats SceneFlow (each on its own input)", "less", ("textured_ppn", "ppn"), ("textured_rgb", "rgb")),
    Claim("SceneFlow+PPN does better on target PPN than on target RGB", "less", ("textured_ppn", "ppn"), ("textured_ppn", "rgb")),
    Claim("Speckle+PPN on target RGB beats SceneFlow on target RGB", "less", ("speckle_ppn", "rgb"), ("textured_rgb", "rgb")),
    Claim("SceneFlow (RGB) fails worst on target PPN", "worst", ("textured_rgb", "ppn")),
)


def _key(row: Row) -> str:
    return "/".join(row)


def evaluate_claims(rows: dict[Row, Any], t: StatsSettings, claims: tuple[Claim, ...] = CLAIMS,
                    metric: str = "epe") -> list[dict[str, Any]]:
    """Every claim on the per-image matrices ``rows[(run, input)]`` ([replicates, images]).

    For ``less`` the test is A vs B. For ``best`` it is A vs each other row, and the claim's p
    is the largest of them (intersection-union), its reverse p the smallest times the number of
    rivals (Bonferroni: some row beats A); ``worst`` mirrors it. The comparison reported (Δ, MDE,
    design) is the one that sets the claim's p: the closest rival."""
    m = len(claims)
    found = []
    for c in claims:
        rivals = [c.b] if c.kind == "less" else [k for k in rows if k != c.a]
        comps = {}
        for r in rivals:
            assert r is not None
            comps[r] = compare_arms(rows[c.a], rows[r], f"{metric}:{_key(c.a)}-{_key(r)}", t, family=m, paired=r[0] == c.a[0])
        if c.kind == "worst":  # A worse than each rival: H1 Δ > 0
            p_each = {r: v["p_greater"] for r, v in comps.items()}
            rev_each = {r: v["p_less"] for r, v in comps.items()}
        else:
            p_each = {r: v["p_less"] for r, v in comps.items()}
            rev_each = {r: v["p_greater"] for r, v in comps.items()}
        rival = max(p_each, key=lambda r: (p_each[r], _key(r)))
        p_rev = min(1.0, len(rivals) * min(rev_each.values()))
        found.append({"claim": c.text, "kind": c.kind, "a": _key(c.a), "b": _key(rival), "metric": metric,
                      "p": p_each[rival], "p_reverse": p_rev, "comparison": comps[rival],
                      "rivals": {_key(r): {"estimate": v["estimate"], "lo": v["lo"], "hi": v["hi"], "p": p_each[r],
                                           "p_reverse": rev_each[r]} for r, v in comps.items()},
                      "a_mean": float(np.mean(rows[c.a])), "b_mean": float(np.mean(rows[rival]))})
    adj, adj_rev = holm([f["p"] for f in found]), holm([f["p_reverse"] for f in found])
    for f, pa, pr in zip(found, adj, adj_rev):
        status: Status = "holds" if pa < t.alpha else "fails" if pr < t.alpha else "not resolved"
        f.update({"p_holm": pa, "p_reverse_holm": pr, "status": status, "alpha": t.alpha})
    return found

"""The prose of ``docs/results.md``: sentences computed from the numbers, caveats stated once."""

from __future__ import annotations


def _ms(s: dict | None, d: int = 2) -> str:
    return "n/a" if not s else f"{s['mean']:.{d}f} ± {s['std']:.{d}f}"


def _cmp_sentence(agg: dict, pair: str, metric: str, unit: str = "") -> str:
    c = agg["comparisons"].get(pair, {}).get(metric)
    if not c:
        return ""
    a, b = pair.split(" vs ")
    sa, sb = agg["heads"][a][metric], agg["heads"][b][metric]
    return (f"{a} {_ms(sa)}{unit} vs {b} {_ms(sb)}{unit}: the difference ({c['difference']:+.3f}) is "
            f"{c['verdict']}.")


def analysis_paragraphs(agg: dict, frame: dict | None) -> str:
    """The analysis section: one paragraph per question, each written only when its numbers exist."""
    paras: list[str] = []
    for write in (_verdicts, _action_error, _mode_coverage, _manifold, _lookahead):
        write(agg, paras)
    _frame_covariance(frame, paras)
    _cost(agg, paras)
    return "\n\n".join(paras)


def _verdicts(agg: dict, paras: list[str]) -> None:
    """The short answer: the rotation-error verdict of every comparison."""
    verdicts = []
    for pair, rows in agg["comparisons"].items():
        c = rows.get("rotation error (deg)")
        if c:
            verdicts.append(f"{pair}: {c['verdict']}" + (f" ({c['better']} lower)" if c["better"] != "neither" else ""))
    if verdicts:
        paras.append("**In short (rotation error on held-out data, 3 training seeds).** " + "; ".join(verdicts) + ".")


def _action_error(agg: dict, paras: list[str]) -> None:
    """Rotation and translation error against the demonstrations."""
    s = [_cmp_sentence(agg, p, "rotation error (deg)", " deg") for p in agg["comparisons"]]
    t = [_cmp_sentence(agg, p, "translation error (units)") for p in agg["comparisons"]]
    paras.append(
        "**Action error.** Geodesic rotation error of each predicted step against the demonstration, and the "
        "translation error in controller units (1 unit = 5 cm), on the held-out split. Rotation: "
        + " ".join(x for x in s if x) + " Translation: " + " ".join(x for x in t if x)
        + " With three seeds of a tiny backbone trained for minutes, only differences beyond the seed spread "
        "mean anything; the absolute errors say how far a CPU-sized model gets on this data, not what "
        "OpenVLA-7B would reach.")


def _mode_coverage(agg: dict, paras: list[str]) -> None:
    """The bimodal scenes: samples near neither mode, scenes with both."""
    heads = agg["heads"]
    if any("near neither mode (bimodal)" in h for h in heads.values()):
        parts = [f"{n}: {_ms(h.get('near neither mode (bimodal)'))} of samples near neither valid target, "
                 f"{_ms(h.get('scenes with both modes'))} of scenes with samples at both"
                 for n, h in heads.items() if "near neither mode (bimodal)" in h]
        scenes = next((r for r in heads.values() if "num_scenes" in r), {}).get("num_scenes")
        l1_note = ""
        if "l1" in heads and "near neither mode (bimodal)" in heads["l1"]:
            nn = heads["l1"]["near neither mode (bimodal)"]["mean"]
            l1_note = (" The l1 head outputs one chunk per observation, so it can never cover both modes; its L1 loss "
                       "makes it regress the per-dimension median, which for two equally likely modes may sit on one of "
                       f"them rather than between them: here {nn:.0%} of its chunks landed near neither mode.")
        paras.append(
            "**Mode coverage.** In the bimodal scenes the first observation admits two expert chunks (one per "
            "target). A sampled chunk counts as near a mode when its net motion is closer to that mode than half "
            "the distance between the modes. " + "; ".join(parts) + "." + l1_note + " A score head can sample "
            "both modes; a high share of its samples near neither mode means its samples are spread wider than "
            "the modes are apart, i.e. imprecise." + (f" {scenes} bimodal scenes per policy" if scenes else "")
            + " make these fractions coarse.")


def _manifold(agg: dict, paras: list[str]) -> None:
    """Orthogonality and determinant errors of the output rotations."""
    heads = agg["heads"]
    man = "; ".join(f"{n} {h['manifold']['orthogonality_error_max']:.1e} / {h['manifold']['determinant_error_max']:.1e}"
                    for n, h in heads.items())
    paras.append(
        "**Manifold validity.** Max `||R^T R - I||_F` / `|det R - 1|` of the output rotations, computed in float32: "
        + man + ". Every head here outputs axis-angle rotations that go through the exponential map, so these are "
        "float32 round-off for all three by construction; the paper's manifold drift concerns heads that regress "
        "rotation matrices, which none of these do.")


def _lookahead(agg: dict, paras: list[str]) -> None:
    """Geodesic jitter between consecutive clean estimates (lie vs euclidean)."""
    heads = agg["heads"]
    jit = {n: h["lookahead_jitter_deg"]["mean"] for n, h in heads.items() if "lookahead_jitter_deg" in h}
    if len(jit) == 2 and "lie" in jit and "euclidean" in jit:
        ml, me = sum(jit["lie"]) / len(jit["lie"]), sum(jit["euclidean"]) / len(jit["euclidean"])
        ratio = me / ml if ml > 0 else float("inf")
        paras.append(
            f"**Look-ahead stability.** Mean geodesic angle between consecutive clean estimates over the "
            f"denoising steps: lie {ml:.2f} deg, euclidean {me:.2f} deg (euclidean / lie = {ratio:.2f}). Both "
            "samplers re-noise the clean estimate with their own map; no orthogonalization step exists in either, "
            "so the paper's explanation (SVD projection amplifying errors) does not apply here and any difference "
            "comes from the noising geometry and what the networks learned.")


def _frame_covariance(frame: dict | None, paras: list[str]) -> None:
    """The frame identity of the two noising geometries."""
    if frame:
        lie_max = max(r["left_translation_error_max"] for r in frame["lie"])
        euc = ", ".join(f"{r['left_translation_error_mean']:.3f} at sigma {r['sigma']}" for r in frame["euclidean"])
        conj = max(max(r["conjugation_error_max"] for r in frame[g]) for g in frame)
        paras.append(
            f"**Frame covariance.** Over the held-out data's twists and random frames h: for SE(3) noising, "
            f"`h exp(perturb(xi0, z, s)) = exp(perturb(log(h exp xi0), z, s))` holds to {lie_max:.1e} (float64), "
            f"i.e. exactly; flat noising of the twist coordinates misses it by {euc} (mean geodesic error). "
            f"Re-expressing a relative motion by conjugation (`xi -> Ad_h xi`) commutes with both geometries "
            f"(max {conj:.1e}), because `Ad_h` is linear: the covariance that separates the two is the one under a "
            "change of the world frame of the pose. This is a property of the noising maps, independent of training.")


def _cost(agg: dict, paras: list[str]) -> None:
    """Chunk latency at batch 1 against the l1 head's."""
    heads = agg["heads"]
    if "l1" in heads:
        base = [r for r in heads["l1"]["k_sweep"]][0]["chunk_latency_ms"]["mean"]
        rows = []
        for n in ("euclidean", "lie"):
            if n in heads:
                for r in heads[n]["k_sweep"]:
                    if r["num_steps"] == 10:
                        rows.append(f"{n} at K=10 {r['chunk_latency_ms']['mean']:.1f} ms "
                                    f"({r['chunk_latency_ms']['mean'] / base:.2f}x l1's {base:.1f} ms)")
        paras.append(
            "**Cost.** Chunk latency at batch 1 on this CPU, backbone included: " + "; ".join(rows)
            + ". The backbone runs once per chunk and the K denoising steps run on cached features, so the score "
            "heads' extra cost is the small denoiser times K (see the speed/quality table and plot). On the tiny "
            "backbone the head is a large share of the total; with OpenVLA-7B the backbone dominates "
            "(`benchmarks/bench_heads.py` measures the mid-size case).")

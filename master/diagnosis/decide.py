"""The decision rule: verdicts only from held-out evidence, one effect after another.

Inputs are the held-out passages, the baseline's predictions for them, the
discretisation error estimate, and every candidate's held-out predictions
with its calibrated parameters.  Nothing fitted in-sample enters the rule.

For each candidate of a step that starts from predictions ŷ (the baseline,
or the model enriched with the effects found so far) at held-out gap
``before``: gap after (``holdout_after``), ``shrink`` = 1 − after/before,
``z`` (significance of the drop of gap² under sensor noise,
:func:`.gap.improvement_z`) and ``explained`` = (before² − after²)/(before² − floor²),
the share of the gap *above the floor* left at this step that the candidate removes.

One step (:func:`decide`):

1. ``none`` when before² ≤ (1 + NONE_MARGIN)·floor²: the gap is at the
   level of sensor noise and model discretisation.
2. A candidate *qualifies* when z ≥ Z_MIN, explained ≥ EXPLAINED_MIN,
   shrink > 0, its parameter's interval excludes the model's own value
   (``holds_baseline``: else its nuisances did the work) and it makes no channel
   significantly worse (per-channel
   z ≥ −Z_WORSE): an effect that fixes the acceleration at the price of the
   displacement (or the reverse) is not the effect at work.  A channel left
   fitted within GAIN_TOLERANCE_REL of its measured energy's amplitude (its
   residual energy below (3 %)² of it) is not made worse in a sense the data
   can tell, however significant the change under noise: a transducer's gain
   is known to a few per cent, and a displacement sensor 1.8 % off in gain
   turns any refit of its channel into a z of −260 (independent field: an
   entry step on top of a payload, the mid-span displacement 1.3 % → 2.1 % off).  No qualifying
   candidate: ``unexplained`` when before² > (1 + UNEXPLAINED_MARGIN)·floor²,
   otherwise ``none``.
3. The best qualifying candidate (lowest held-out gap) is the verdict.  Any
   other qualifying candidate that it does not beat clearly — the drop from
   that candidate's prediction to the best's is not significant (z < Z_SEP)
   or explains less than SEP_MIN more of the excess — is listed in
   ``confounded_with``.
4. Parsimony: an entry step or a rail joint is a special rail profile, and
   ``bridge_stiffness`` is ``temperature_stiffness`` with per_degree = 0, so
   when the general effect and its special case are not clearly separated
   and the general fit reduces to the special case (a profile always; the
   temperature effect where per_degree's 90 % interval holds 0), the
   simpler one is the verdict and the general one is not a confound.

Several effects (:func:`forward_select`): after a verdict, while the gap
left is above the floor (rule 1) and fewer than MAX_EFFECTS effects are
found, every candidate not yet found and not confounded with one found is
fitted again *on top of* the effects found (:class:`Search`) and the same
step decides on held-out passages, from the enriched model's predictions.
The most promising candidates of a step are also scored with the earlier
effects fitted again on top of them (kept where that lowers the held-out
gap or leaves it at the floor), and a later effect that no longer improves
the final model significantly, or removes less than SHARE_MIN of the
baseline's excess in it, is dropped; a general effect whose final refit reduces to one of
its special cases gives way to it where the two are not clearly separated (rule 4 again,
after the refits).  When no single effect qualifies, the best
significant one (explaining at least PART_MIN) may start the search: a second
effect on top of it must pass the step's guards with PART_MIN in place of
EXPLAINED_MIN, and the pair is accepted when together the two remove at least
PAIR_EXPLAINED_MIN of the excess (the same bar as one effect's: on the
independent field even the true pair, with the field's own step shape and
place, removes only 72 % of an entry step + payload campaign's excess; the
rest is model form the catalogue does not hold).  A step that finds no
qualifying candidate ends the search: what is left is ``unexplained`` (rule
2's margin) or at the floor (``none``).  Each effect k found gets its *share* of the baseline's excess
that it removes,

    share_k = (max(g²_{k−1}, f²) − max(g²_k, f²)) / (g²_0 − f²),

g_k the held-out gap after the first k effects, f the floor; the shares and
``remaining_share`` = (max(g²_K, f²) − f²)/(g²_0 − f²) add up to 1.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

import numpy as np

from .effects import CATALOGUE
from .gap import breakdown, gap_of, improvement_z, relative_residual

NONE_MARGIN = 0.25
UNEXPLAINED_MARGIN = 1.0
Z_MIN = 5.0
EXPLAINED_MIN = 0.6
Z_SEP = 3.0
SEP_MIN = 0.1
Z_WORSE = 5.0
GAIN_TOLERANCE_REL = 0.03  # a channel fitted this close (in amplitude) is not made worse
MAX_EFFECTS = 3
JOINT_CANDIDATES = 2
PART_MIN = 0.2             # a first effect that explains this much may start a pair
PAIR_EXPLAINED_MIN = 0.6   # what a pair must explain together when neither qualifies alone
SHARE_MIN = 0.05           # a later effect must remove this share of the baseline's excess
# effect -> the simpler catalogue effects that are special cases of it (parsimony)
NESTED = {e.id: e.special_cases for e in CATALOGUE.values() if e.special_cases}


@dataclass(frozen=True)
class Thresholds:
    none_margin: float = NONE_MARGIN
    unexplained_margin: float = UNEXPLAINED_MARGIN
    z_min: float = Z_MIN
    explained_min: float = EXPLAINED_MIN
    z_sep: float = Z_SEP
    sep_min: float = SEP_MIN
    z_worse: float = Z_WORSE
    gain_tolerance: float = GAIN_TOLERANCE_REL
    max_effects: int = MAX_EFFECTS
    joint_candidates: int = JOINT_CANDIDATES
    part_min: float = PART_MIN
    pair_explained_min: float = PAIR_EXPLAINED_MIN
    share_min: float = SHARE_MIN

    def __post_init__(self):
        if not (isinstance(self.max_effects, int) and self.max_effects >= 1):
            raise ValueError(f"Thresholds.max_effects = {self.max_effects!r} must be an "
                             "integer ≥ 1")

    def floor_gap2(self, floor: float) -> float:
        """Rule 1's bar on gap²: (1 + none_margin)·floor²."""
        return (1.0 + self.none_margin) * floor ** 2

    def at_floor(self, gap: float, floor: float) -> bool:
        """Rule 1: a held-out ``gap`` this close to the ``floor`` is noise and discretisation."""
        return gap ** 2 <= self.floor_gap2(floor)

    def as_dict(self) -> dict:
        return dict(none_margin=self.none_margin, unexplained_margin=self.unexplained_margin,
                    z_min=self.z_min,
                    explained_min=self.explained_min, z_sep=self.z_sep, sep_min=self.sep_min,
                    z_worse=self.z_worse, gain_tolerance=self.gain_tolerance,
                    max_effects=self.max_effects,
                    joint_candidates=self.joint_candidates, part_min=self.part_min,
                    pair_explained_min=self.pair_explained_min, share_min=self.share_min)


@dataclass(frozen=True)
class Level:
    """Where a step starts: held-out ``gap`` of its predictions, the ``floor`` (noise and
    discretisation of the baseline's held-out passages) and ``signal``, the measured
    energy per channel S_c that weights the gap (dimensionless gaps)."""

    gap: float
    floor: float
    signal: np.ndarray


def spoils_a_channel(c: dict, t: Thresholds) -> bool:
    """Whether scored candidate ``c`` makes a channel worse: its z < −``t.z_worse`` and,
    where the scores have them, its relative residual energy left above
    ``t.gain_tolerance``² (the module docstring, rule 2)."""
    rel = c.get("residual_rel_channels")
    if rel is None:
        return min(c["z_channels"]) < -t.z_worse
    return any(z < -t.z_worse and r > t.gain_tolerance ** 2
               for z, r in zip(c["z_channels"], rel))


def _sort_best_first(scored: list) -> list:
    return sorted(scored, key=lambda c: (c["holdout_after"] is None,
                                         c["holdout_after"] if c["holdout_after"] is not None
                                         else math.inf))


def score_step(held, base, level, candidates) -> list:
    """Held-out scores of every candidate against the step's predictions ``base``
    (per held-out passage), best first; candidates without predictions (failed, not
    applicable) keep None scores."""
    before, floor = level.gap, level.floor
    excess = before ** 2 - floor ** 2
    scored = []
    for c in candidates:
        c = dict(c)
        preds = c.get("holdout_predictions")
        if c.get("status") == "ok" and preds is not None:
            after = gap_of(held, preds, level.signal)
            c.update(holdout_before=before, holdout_after=after,
                     shrink=1.0 - after / before if before > 0 else 0.0,
                     z=improvement_z(held, base, preds, level.signal),
                     z_channels=np.atleast_1d(improvement_z(held, base, preds, level.signal,
                                                            per_channel=True)).tolist(),
                     residual_rel_channels=relative_residual(held, preds,
                                                             level.signal).tolist(),
                     explained=(before ** 2 - after ** 2) / excess if excess > 0 else 0.0)
        else:
            c.update(holdout_before=before, holdout_after=None, shrink=None, z=None,
                     explained=None)
        scored.append(c)
    return _sort_best_first(scored)


def score_candidates(held, base, disc, candidates, bands, lowpass_hz):
    """Held-out breakdown of the baseline and the held-out scores of every candidate.

    ``base`` and each candidate's ``holdout_predictions`` are lists aligned
    with ``held``; ``disc`` the discretisation error estimates (floor).
    Returns (breakdown, scored candidates sorted best first).
    """
    bd = breakdown(held, base, bands, lowpass_hz, extra_floor=disc)
    return bd, score_step(held, base, Level(bd.gap, bd.floor, bd.signal), candidates)


def decide(held, base, bd, scored, thresholds: Thresholds = Thresholds()) -> dict:
    """Verdict of one step, confounds and the reasons, from the scored candidates (best first).

    ``bd``: the step's :class:`Level` (or the baseline's breakdown, which has the
    same ``gap``, ``floor`` and ``signal``).  Besides ``verdict`` and
    ``confounded_with`` the result holds ``chosen`` (the verdict's candidate, or
    None) and ``excluded`` (the verdict and every qualifying candidate it is not
    clearly separated from, nested special cases included: they are not tried
    again on top of it).
    """
    t = thresholds
    before, floor = bd.gap, bd.floor
    out = {"verdict": None, "confounded_with": [], "reasons": [], "chosen": None,
           "excluded": [], "floor": floor, "before": before,
           "gap_to_floor_ratio": before / floor if floor > 0 else math.inf}
    if t.at_floor(before, floor):
        out["verdict"] = "none"
        out["reasons"].append(f"held-out gap {before:.4g} is within the noise/discretisation "
                              f"floor {floor:.4g} (margin {t.none_margin:g} on gap²)")
        return out
    ok = [c for c in scored if c["holdout_after"] is not None]
    qualifying = [c for c in ok if c["z"] >= t.z_min and c["explained"] >= t.explained_min
                  and c["shrink"] > 0 and not spoils_a_channel(c, t)
                  and not c.get("holds_baseline")]
    if not qualifying:
        best = ok[0] if ok else None
        if before ** 2 <= (1.0 + t.unexplained_margin) * floor ** 2:
            out["verdict"] = "none"
            out["reasons"].append(
                f"held-out gap {before:.4g} is close to the floor {floor:.4g} and no candidate "
                f"explains the small excess: it is taken for model form and noise "
                f"(an 'unexplained' verdict needs gap² > {1 + t.unexplained_margin:g}·floor²)")
            return out
        out["verdict"] = "unexplained"
        out["reasons"].append(
            "no candidate removes a significant and large share of the held-out gap above the "
            "floor without making a channel worse"
            + (f" (best: {best['effect']}, explained {best['explained']:.2f}, z {best['z']:.1f}, "
               f"per channel " + " / ".join(f"{z:.1f}" for z in best["z_channels"]) + ")"
               if best else ""))
        return out
    best = qualifying[0]
    confounds = []
    for c in qualifying[1:]:
        z_sep = improvement_z(held, c["holdout_predictions"], best["holdout_predictions"],
                              bd.signal)
        c["z_vs_best"] = z_sep
        if z_sep < t.z_sep or best["explained"] - c["explained"] < t.sep_min:
            confounds.append(c)
    unseparated = [best] + confounds
    simpler = [c for c in confounds if _reduces(best, c)]
    if simpler:
        out["reasons"].append(f"{simpler[0]['effect']} is a special case of {best['effect']} "
                              f"and explains the gap as well: the simpler effect is preferred")
        confounds = [c for c in confounds if c is not simpler[0]]
        best = simpler[0]
    # a special case beside the general effect it reduces to is no confound of it (nor the
    # general effect of its special case): the verdict names the simpler of the two
    confounds = [c for c in confounds if not _nested_pair(best, c)]
    out["verdict"] = best["effect"]
    out["chosen"] = best
    out["confounded_with"] = [c["effect"] for c in confounds]
    out["excluded"] = [c["effect"] for c in unseparated]
    out["reasons"].append(f"{best['effect']} removes {best['explained']:.0%} of the held-out gap "
                          f"above the floor (z = {best['z']:.1f}, shrink {best['shrink']:.2f})")
    if confounds:
        out["reasons"].append("not clearly better than " + ", ".join(
            f"{c['effect']} (explained {c['explained']:.0%})" for c in confounds))
    return out


def _reduces(general: dict, simple: dict) -> bool:
    """Whether candidate ``simple`` is a special case of candidate ``general`` and
    ``general``'s fit reduces to it (:meth:`.effects.base.Effect.reduces_to`)."""
    return simple["effect"] in NESTED.get(general["effect"], ()) and \
        CATALOGUE[general["effect"]].reduces_to(simple["effect"],
                                                general.get("parameters") or {},
                                                general.get("intervals") or {})


def _nested_pair(a: dict, b: dict) -> bool:
    """Whether candidates ``a`` and ``b`` are a general effect and a special case it
    reduces to, in either order."""
    return _reduces(a, b) or _reduces(b, a)


def shares(gaps, floor: float) -> tuple[list[float], float]:
    """(share of each effect, unexplained share) from the held-out gaps g_0 (baseline),
    g_1, …, g_K after each effect found and the floor (module docstring); all zero when
    the baseline is at the floor."""
    g2 = [max(g * g, floor * floor) for g in gaps]
    total = g2[0] - floor * floor
    if total <= 0:
        return [0.0] * (len(gaps) - 1), 0.0
    each = [max(g2[k - 1] - g2[k], 0.0) / total for k in range(1, len(g2))]
    return each, (g2[-1] - floor * floor) / total


class Search(ABC):
    """What forward selection asks of the models (the diagnosis implements it with
    simulations and fits; tests with made-up predictions).  ``found`` is always a list of
    candidate dicts (``effect``, ``parameters``, ``holdout_predictions`` …) in the order
    the effects were found; every prediction is one (C, n) array per held-out passage."""

    @abstractmethod
    def candidates(self, found: list, excluded: list) -> list:
        """Every candidate not in ``excluded`` fitted on top of the effects ``found``; each
        one's ``holdout_predictions`` are of the model with ``found`` *and* it."""

    def refit(self, found: list, k: int) -> dict | None:
        """Effect ``found[k]`` fitted again on top of the other effects found; its
        ``holdout_predictions`` are of the model with all of them (None: not possible)."""
        return None

    def fit_in_place(self, found: list, k: int, effect_id: str) -> dict | None:
        """Effect ``effect_id`` fitted in place of ``found[k]``, on top of the other effects
        found; its ``holdout_predictions`` are of the model with them and it (None: not
        possible, e.g. ``effect_id`` is not a candidate of this diagnosis)."""
        return None

    @abstractmethod
    def predict(self, found: list) -> list:
        """Held-out predictions of the model with the effects ``found`` (as calibrated)."""


def _sweep(held, signal, search, cands: list, g: float, indices, floor_gap2: float = 0.0):
    """Fit ``cands[k]`` again on top of the others for k in ``indices`` (in turn); a refit is
    kept when it lowers the held-out gap ``g`` of the model with all of them, or when its
    gap² is at the floor (≤ ``floor_gap2``: the floor's gap² with the none margin): there
    the held-out passages cannot tell the two calibrations apart, and the refit is the one
    of the model with every effect found (field14 of the independent field: damping
    0.0271 fitted before the entry step was found, 0.0281 on top of it, true 0.0297; held-out
    gaps 0.0721 and 0.0730 at a floor of 0.069).  Returns (per candidate the kept refit or
    None, the predictions and gap of the last kept state (None, ``g`` if none), records of
    every refit tried)."""
    cands = list(cands)
    news = [None] * len(cands)
    preds, records = None, []
    for k in indices:
        new = search.refit(cands, k)
        if new is None or new.get("status") != "ok" or new.get("holdout_predictions") is None:
            continue
        g_new = gap_of(held, new["holdout_predictions"], signal)
        keep = g_new < g or g_new ** 2 <= floor_gap2
        records.append({"effect": cands[k]["effect"],
                        "on_top_of": [c["effect"] for j, c in enumerate(cands) if j != k],
                        "parameters": new.get("parameters", {}), "holdout_after": g_new,
                        "kept": keep})
        if keep:
            cands[k] = news[k] = new
            preds, g = new["holdout_predictions"], g_new
    return news, preds, g, records


def _prefer_special_cases(held, search, found: list, preds, g: float, level, t):
    """Rule 4 (parsimony) after the refits: a general effect found whose final fit (refitted
    on top of the later effects) reduces to one of its special cases is replaced by that
    special case, fitted in its place on top of the others, where the held-out passages do
    not clearly tell the two apart — the step's separation rule, with the share of the
    baseline's excess in place of the step's: the drop from the special case's predictions
    to the general one's has z < Z_SEP or removes less than SEP_MIN of the excess.  At the
    step the general fit could not reduce because a later effect's misfit was still in the
    records (independent field08: temperature_stiffness's per_degree 1.08e-3 [4.2e-4,
    1.7e-3] before the rail joint was found, 1.4e-4 [−1.0e-4, 3.7e-4] on top of it).
    Updates ``found`` in place; returns (predictions, gap, reasons)."""
    reasons = []
    excess = level.gap ** 2 - level.floor ** 2
    for k, f in enumerate(found):
        options = []
        for s in NESTED.get(f["effect"], ()):
            if any(x["effect"] == s for x in found) or not _reduces(f["candidate"],
                                                                     {"effect": s}):
                continue
            new = search.fit_in_place([x["candidate"] for x in found], k, s)
            if new is None or new.get("status") != "ok" or new.get("holdout_predictions") is None:
                continue
            g_new = gap_of(held, new["holdout_predictions"], level.signal)
            z = improvement_z(held, new["holdout_predictions"], preds, level.signal)
            lost = (max(g_new ** 2, level.floor ** 2) - max(g ** 2, level.floor ** 2)) / excess \
                if excess > 0 else 0.0
            if z < t.z_sep or lost < t.sep_min:
                options.append((g_new, s, new, z, lost))
        if not options:
            continue
        g_new, s, new, z, lost = min(options, key=lambda o: o[0])
        reasons.append(
            f"{f['effect']} fitted on top of the other effects found reduces to its special "
            f"case {s}, which explains the gap as well in its place (held-out gap {g_new:.4g} "
            f"against {g:.4g}; z = {z:.1f}, {lost:+.1%} of the baseline's excess): the simpler "
            "effect is preferred")
        f.update(effect=s, candidate=new, refined=True, general=f["effect"],
                 confounded_with=[e for e in f["confounded_with"] if e not in (s, f["effect"])])
        preds, g = new["holdout_predictions"], g_new
    return preds, g, reasons


def _next_step(held, search, found: list, excluded: list, preds, level, t):
    """One step of forward selection on top of the candidates ``found`` (predictions
    ``preds``, gap ``level.gap``): (scored candidates, decision, refit records)."""
    candidates = search.candidates(found, excluded)
    step_scored = score_step(held, preds, level, candidates)
    # the most promising candidates together with the earlier effects fitted again on
    # top of them (an effect found first absorbed part of the later ones)
    promising = [c for c in step_scored if c["holdout_after"] is not None
                 and c["shrink"] > 0 and c["z"] >= t.z_min
                 and c["explained"] >= 0.5 * t.explained_min][:t.joint_candidates]
    joint, refits = [], []
    for c in promising:
        news, q, g_new, rec = _sweep(held, level.signal, search, list(found) + [c],
                                     c["holdout_after"], range(len(found)),
                                     t.floor_gap2(level.floor))
        refits += rec
        if any(n is not None for n in news[:-1]):
            joint.append({**c, "holdout_predictions": q, "joint_refits": news[:-1],
                          "on_its_own": {"holdout_after": c["holdout_after"]}})
        else:
            joint.append(c)
    rest = [c for c in step_scored if not any(c is p for p in promising)]
    step_scored = score_step(held, preds, level, joint + rest)
    return step_scored, decide(held, preds, level, step_scored, t), refits


def forward_select(held, base, bd, scored, search: Search | None = None,
                   thresholds: Thresholds = Thresholds()) -> dict:
    """The effects at work, strongest first, each decided on held-out passages.

    ``base``: the baseline's held-out predictions; ``bd``: its breakdown (or a
    :class:`Level`); ``scored``: the first step's scored candidates
    (:func:`score_candidates`); ``search`` (:class:`Search`): the fits on top of
    the effects found (None: one effect at most).

    From the second step on, the promising candidates (shrink > 0, z ≥ Z_MIN and
    at least half the explained share a verdict needs; at most
    ``thresholds.joint_candidates``) are scored with the effects found fitted
    again on top of them, each in turn, kept where that lowers the held-out gap
    or leaves it at the floor (an effect found first was calibrated without the
    later ones and absorbed part of them); after such a step the newest effect
    is fitted again on top of the refitted ones.  When the search ends, every
    effect after the first must still improve the final model significantly
    (z ≥ Z_MIN, no channel worse, lower gap than without it) or it is dropped.  The shares follow the
    order found with the final parameters (g_k from ``search.predict`` of the
    first k effects).

    Returns the first step's :func:`decide` result (``verdict``,
    ``confounded_with``, ``reasons`` …) extended by ``verdicts`` (one dict per
    effect found: effect, candidate (the final fit), step, ``evidence`` (held-out
    before/after, shrink, z, explained of the step that found it),
    confounded_with, ``refined``, holdout_before/after g_{k−1}, g_k with the
    final parameters, share), ``remaining`` (``none`` or ``unexplained``: what
    is left after the effects found), ``remaining_share`` (the share of the
    baseline's excess left), ``gaps`` (g_0 … g_K), ``holdout_after`` (g_K),
    ``path_predictions`` (held-out predictions with the first k effects, k = 0 … K),
    ``final_predictions``, ``steps`` (each later step's scored candidates, its
    verdict and reasons), ``refits`` and ``dropped``.
    """
    t = thresholds
    level = Level(bd.gap, bd.floor, bd.signal)
    first = decide(held, base, level, scored, t)
    out = dict(first)
    found, steps, refits = [], [], []
    decision = first
    excluded = set()
    preds, g = base, level.gap
    pending, tentative = None, None
    if first["verdict"] == "unexplained" and search is not None and t.max_effects > 1:
        # no single effect qualifies: does the best significant one, with a second on top
        # of it, explain the excess together (each step's guards, a higher bar together)?
        starts = [c for c in scored if c["holdout_after"] is not None and c["shrink"] > 0
                  and c["z"] >= t.z_min and not spoils_a_channel(c, t)
                  and not c.get("holds_baseline")
                  and c["explained"] >= t.part_min][:1]
        for c0 in starts:
            lvl = Level(c0["holdout_after"], level.floor, level.signal)
            if t.at_floor(lvl.gap, level.floor):
                continue
            # the second of a pair needs what the first needed (z, no channel worse, at
            # least PART_MIN of what is left); the pair together needs PAIR_EXPLAINED_MIN
            step_scored, d, rec = _next_step(held, search, [c0], [c0["effect"]],
                                             c0["holdout_predictions"], lvl,
                                             replace(t, explained_min=t.part_min))
            refits += rec
            together = None
            if d["chosen"] is not None:
                g2 = d["chosen"]["holdout_after"]
                together = (level.gap ** 2 - g2 ** 2) / (level.gap ** 2 - level.floor ** 2)
            steps.append({"step": 2, "on_top_of": [c0["effect"]], "candidates": step_scored,
                          "reasons": d["reasons"] + ([f"together they remove {together:.0%} of "
                                                      "the baseline's excess"]
                                                     if together is not None else []),
                          "verdict": d["verdict"], "tentative": True})
            if together is not None and together >= t.pair_explained_min:
                tentative = c0["effect"]
                pending = (step_scored, d, [])
                decision = {"chosen": c0, "confounded_with": [], "excluded": [c0["effect"]]}
                steps.pop()       # recorded again below as the second step
                break
    while decision["chosen"] is not None:
        chosen = decision["chosen"]
        if any(f["effect"] == chosen["effect"] for f in found):
            raise ValueError(f"forward selection: {chosen['effect']} was offered again on top "
                             "of itself")
        for k, new in enumerate(chosen.get("joint_refits", ())):
            if new is not None:
                found[k]["candidate"], found[k]["refined"] = new, True
        found.append({"effect": chosen["effect"], "candidate": chosen, "step": len(found) + 1,
                      "evidence": {k: chosen[k] for k in ("holdout_before", "holdout_after",
                                                          "shrink", "z", "explained")},
                      "confounded_with": decision["confounded_with"], "refined": False})
        excluded |= set(decision["excluded"])
        preds, g = chosen["holdout_predictions"], chosen["holdout_after"]
        if search is None:
            break
        if any(f["refined"] for f in found[:-1]):
            # the newest was fitted on top of the earlier effects before they were refitted
            news, q, g_new, rec = _sweep(held, level.signal, search,
                                         [f["candidate"] for f in found], g, [len(found) - 1],
                                         t.floor_gap2(level.floor))
            refits += rec
            if news[-1] is not None:
                found[-1]["candidate"], found[-1]["refined"] = news[-1], True
                preds, g = q, g_new
        if len(found) >= t.max_effects or t.at_floor(g, level.floor):
            break
        step_level = Level(g, level.floor, level.signal)
        if pending is not None:
            step_scored, decision, rec = pending
            pending = None
        else:
            step_scored, decision, rec = _next_step(held, search, [f["candidate"] for f in found],
                                                    sorted(excluded), preds, step_level, t)
        refits += rec
        steps.append({"step": len(found) + 1, "on_top_of": [f["effect"] for f in found],
                      "candidates": step_scored, "reasons": decision["reasons"],
                      "verdict": decision["verdict"]})
    dropped, drop_reasons = [], []
    if search is not None and found:
        preds, g, special = _prefer_special_cases(held, search, found, preds, g, level, t)
        drop_reasons += special
        if found[0].get("general") is not None:
            out.update(verdict=found[0]["effect"], chosen=found[0]["candidate"],
                       confounded_with=found[0]["confounded_with"])
    if search is not None and len(found) > 1:
        # backward check: every effect after the first must still improve the final model
        # significantly (with the joint refits a later effect can be credited with what
        # refitting the earlier ones gained)
        for k in range(len(found) - 1, 0, -1):
            without = search.predict([f["candidate"] for j, f in enumerate(found) if j != k])
            g_without = gap_of(held, without, level.signal)
            z = improvement_z(held, without, preds, level.signal)
            zc = np.atleast_1d(improvement_z(held, without, preds, level.signal,
                                             per_channel=True))
            f2 = level.floor ** 2
            excess = level.gap ** 2 - f2
            share_k = ((max(g_without ** 2, f2) - max(g ** 2, f2)) / excess
                       if excess > 0 else 0.0)
            if g_without <= g or z < t.z_min or float(zc.min()) < -t.z_worse \
                    or share_k < t.share_min:
                dropped.append({"effect": found[k]["effect"], "z": z,
                                "holdout_without": g_without, "holdout_with": g})
                drop_reasons.append(
                    f"{found[k]['effect']} dropped: without it the model with the other effects "
                    f"found has held-out gap {g_without:.4g} against {g:.4g} with it "
                    f"(z = {z:.1f}, share {share_k:.1%} of the baseline's excess; an effect "
                    f"must keep z ≥ {t.z_min:g} and a share ≥ {t.share_min:.0%} in the final "
                    "model)")
                found.pop(k)
                preds, g = without, g_without
        for j, f in enumerate(found):
            f["step"] = j + 1
    if tentative is not None and len(found) < 2:
        # the effect that started the search does not qualify alone: back to step 1's verdict
        drop_reasons.append(f"{tentative} qualifies only with a second effect, and none is "
                            "left: the verdict stays unexplained")
        found, preds, g = [], base, level.gap
    if tentative is not None and found:
        out.update(verdict=found[0]["effect"], confounded_with=[])
        out["reasons"] = [f"no single effect qualifies; {found[0]['effect']} "
                          f"(explained {found[0]['evidence']['explained']:.0%} alone) and "
                          f"{', '.join(f['effect'] for f in found[1:])} on top of it remove "
                          f"together at least {t.pair_explained_min:.0%} of the held-out gap "
                          "above the floor"] + out["reasons"]
    path = [base]    # held-out predictions with the first k effects found, k = 0 … K
    if dropped or any(f["refined"] for f in found):
        path += [search.predict([f["candidate"] for f in found[:k]])
                 for k in range(1, len(found))]
    else:
        path += [f["candidate"]["holdout_predictions"] for f in found[:-1]]
    if found:
        path.append(preds)
    gaps = [level.gap] + [gap_of(held, q, level.signal) for q in path[1:]]
    for k, f in enumerate(found, 1):
        f["holdout_before"], f["holdout_after"] = gaps[k - 1], gaps[k]
    if not found:
        remaining = first["verdict"]
    else:   # rule 2's margin: an excess this large that no candidate removes is unexplained
        remaining = ("unexplained" if g ** 2 > (1.0 + t.unexplained_margin) * level.floor ** 2
                     else "none")
    each, left = shares(gaps, level.floor)
    for f, s in zip(found, each):
        f["share"] = s
    for s in steps:
        out["reasons"] += [f"step {s['step']} (on top of {', '.join(s['on_top_of'])}): {r}"
                           for r in s["reasons"]]
    out["reasons"] += drop_reasons
    for f in found:
        if f["refined"] and not f.get("general"):
            out["reasons"].append(
                f"{f['effect']} fitted again on top of the other effects found (lower held-out "
                f"gap): " + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                                      for k, v in f["candidate"].get("parameters", {}).items()))
    if found and remaining == "unexplained":
        out["reasons"].append(
            f"after {', '.join(f['effect'] for f in found)} the held-out gap {g:.4g} is "
            f"still above the floor {level.floor:.4g}: {left:.0%} of the excess is unexplained")
    out.update(verdicts=found, remaining=remaining, remaining_share=left, gaps=gaps,
               holdout_after=g, final_predictions=preds, path_predictions=path, steps=steps,
               refits=refits, dropped=dropped)
    return out

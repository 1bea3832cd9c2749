"""The work-precision study's report.md: the default's stated error, the observed orders,
the time-error estimate against the measured error, the switch pressure against the mesh,
the noise floor, the cheapest run per error level and every run, from the study's rows."""
from __future__ import annotations

import math

import numpy as np

from hopper_fenicsx.silo.wall_measures import CORNER, TRANSITION_SEGMENTS

# The summary measures: the whole walls', and without each wall's TRANSITION_SEGMENTS next
# to the bin-hopper transition (whose pressures do not converge; docs/accuracy.md).
SUMMARY = ("segment_normal", "profile", "segment_normal_away", "profile_away")

def observed_order(steps: list[float], errs: list[float]) -> float:
    """The slope of log(error) against log(step) (least squares); nan with fewer than
    two usable points."""
    pairs = [(math.log(h), math.log(e)) for h, e in zip(steps, errs)
             if e > 0 and math.isfinite(e)]
    if len(pairs) < 2:
        return math.nan
    x, y = np.array(pairs).T
    return float(np.polyfit(x, y, 1)[0])


# ----------------------------------------------------------------------------- the study
def fits(rows: list[dict]) -> dict:
    """Observed orders: the slope of each error against h (families h, P1) and dt."""
    out = {}
    for family, knob in (("h", "mesh_size"), ("P1", "mesh_size"), ("dt", "dt"),
                         ("bdf2", "dt")):
        members = [r for r in rows if r["family"] == family and not r["reference"]
                   and r["completed"]]
        for measure in (*SUMMARY, "discharge"):
            out[(family, measure)] = observed_order([r[knob] for r in members],
                                                    [r.get(measure, math.nan) for r in members])
    return out


def best(row: dict, measure: str) -> float:
    """A run's error in `measure`: against its family's Richardson extrapolation where
    there is one, else against the family's finest run."""
    value = row.get(f"{measure}_rx", math.nan)
    return value if math.isfinite(value) else row.get(measure, math.nan)


def estimated_totals(rows: list[dict]) -> list[dict]:
    """For each run on the study's two lines (h and P1 at the base dt, dt on the base
    mesh): its own family's error plus the base run's error in the other knob, a bound on
    its total error (spatial and temporal errors add at most), per summary measure."""
    base_h = next((r for r in rows if r["family"] == "h" and r["base"]), None)
    base_dt = next((r for r in rows if r["family"] == "dt" and r["base"]), None)
    out = []
    for r in rows:
        if (r["family"] not in ("h", "P1", "dt", "bdf2") or not r["completed"]
                or not (base_h and base_dt) or r["reference"]):
            continue  # (a family's reference is measured against itself: error unknown)
        other = base_dt if r["family"] in ("h", "P1") else base_h
        totals = {m: best(r, m) + best(other, m) for m in SUMMARY}
        out.append({**r, **{f"total_{m}": v for m, v in totals.items()}})
    return out


def pct(value) -> str:
    return "n/a" if not math.isfinite(value) else f"{100 * value:.2g}%"


def report(spec, base, key, rows, outcomes, elapsed, ranks, richardson_orders=None) -> str:
    """report.md: the default's error, the cheapest run per error level, the orders and
    the noise floor."""
    richardson_orders = richardson_orders or {}
    done = [r for r in rows if r["completed"]]
    h0, _, dt0, rtol0, mode0, _ = key  # the base run's knobs (work_precision.base_key)
    changed = f" with `{' '.join(spec.overrides)}`" if spec.overrides else ""
    lines = [f"# Work-precision study: `{spec.scene}`{changed}", "",
             f"{len(outcomes)} runs, {elapsed:.0f} s on {ranks} rank(s); window t = 0 to "
             f"{spec.t_end:g} s, compared at t = {', '.join(f'{t:g}' for t in spec.times)} s; "
             f"base: mesh_size {h0:g}, P{base.solver.degree}, dt {dt0:g}, rtol {rtol0:g}, "
             f"{mode0}. Errors are relative to the reference's largest value on that wall, "
             "the worse wall and (unless a time is given) the worst output time; `segment "
             "forces`: the worst of ten equal segments of a wall (normal force); `profile`: "
             "the RMS of the facet-mean normal pressure along a wall without the 5% next to "
             "each end; `away`: the same without each wall's "
             f"{TRANSITION_SEGMENTS} segments next to the bin-hopper transition, and "
             "`transition`: the worst segment force among those. `(R)`: against the "
             "family's Richardson extrapolation, else against its finest run; both dt "
             "families against the second-order one's. Definitions: "
             "`hopper_fenicsx/studies/work_precision.py`.", "",
             "## The default's own error", ""]
    lines += _default_section(spec, rows, done, h0, dt0, richardson_orders)
    failed = [o for o in outcomes.values() if not o.ok]
    if failed:
        lines += ["## Runs that failed", "",
                  *[f"- {o.run.name}: {o.message}" for o in failed], ""]
    lines += _orders_section(fits(rows), richardson_orders)
    lines += _estimate_section(spec, done)
    lines += _switch_section(done)
    lines += _noise_section(done)
    lines += _cheapest_section(rows)
    lines += _runs_section(rows)
    return "\n".join(lines) + "\n"


def _row_of(done, family, **knobs):
    return next((r for r in done if r["family"] == family
                 and all(r[k] == v for k, v in knobs.items())), None)


def _default_section(spec, rows, done, h0, dt0, richardson_orders) -> list[str]:
    default_h, default_dt = _row_of(done, "h", mesh_size=h0), _row_of(done, "dt", dt=dt0)
    ref_h = next((r for r in done if r["family"] == "h" and r["reference"]), None)
    ref_dt = next((r for r in done if r["family"] in ("dt", "bdf2") and r["reference"]),
                  None)
    if not (default_h and default_dt and ref_h and ref_dt):
        return []
    lines = []
    time_ref = f"dt {ref_dt['dt']:g} ({ref_dt['family']}) on mesh_size {h0:g}"
    rows_of = [("Spatial", default_h, f"mesh_size {ref_h['mesh_size']:g} at dt {dt0:g}"),
               ("Temporal", default_dt, time_ref)]
    second = _row_of(done, "bdf2", dt=dt0)
    if second:
        rows_of.append(("Temporal under `time.scheme = \"bdf2\"`", second, time_ref))
    for label, row, against in rows_of:
        family = row["family"]
        tag = " (R)" if family in richardson_orders else ""
        per_time = ", ".join(
            f"t = {t:g}: {pct(best(row, f'segment_normal@{t:g}'))} / "
            f"{pct(best(row, f'profile@{t:g}'))}" for t in spec.times)
        lines.append(f"- {label}{tag} (against {against}): segment forces / profiles "
                     f"{per_time}; away from the transition "
                     f"{pct(best(row, 'segment_normal_away'))} / "
                     f"{pct(best(row, 'profile_away'))}; the transition's segments "
                     f"{pct(best(row, 'transition'))}; discharged mass "
                     f"{pct(best(row, 'discharge'))}.")
    for family, name in (("dt", "as it is"), ("bdf2", "under BDF2 at the same dt")):
        total = [t for t in estimated_totals(rows) if t["family"] == family
                 and t["dt"] == dt0 and t["mesh_size"] == h0]
        if total:
            t = total[0]
            lines.append(f"- Both together ({name}), at most: segment forces / profiles "
                         f"{pct(t['total_segment_normal'])} / {pct(t['total_profile'])}; "
                         f"away from the transition {pct(t['total_segment_normal_away'])} / "
                         f"{pct(t['total_profile_away'])} (the worst output time).")
    lines.append(f"- Model, not discretisation (the filled bin wall against Janssen over "
                 f"25-75% of the depth): {pct(default_h.get('janssen_model', math.nan))} "
                 "at its worst station.")
    return lines + [""]


def _orders_section(fit, richardson_orders) -> list[str]:
    lines = ["## Observed orders", "",
             "Slopes of the error against the finest run (log-log least squares over the "
             "coarser levels), and Richardson's order of the three finest levels' profiles "
             "(where they shrink at an order between 0.5 and 4).", "",
             "| family | segment forces | profiles | discharged mass | Richardson |",
             "|---|---|---|---|---|"]
    # (the dt family's Richardson limit is the second-order family's when there is one)
    for family in ("h", "P1", "dt", "bdf2"):
        values = [fit.get((family, m), math.nan) for m in ("segment_normal", "profile",
                                                           "discharge")]
        rich = (richardson_orders.get(family, math.nan) if family in ("h", "bdf2")
                else math.nan)
        lines.append(f"| {family} | " + " | ".join(
            "n/a" if not math.isfinite(v) else f"{v:.2f}" for v in [*values, rich]) + " |")
    return lines


def _estimate_section(spec, done) -> list[str]:
    lines = ["", "## The time-error estimate", "",
             "What `time.error_estimate = true` states for a run (its window means against "
             "a run at twice its step; `hopper_fenicsx/outputs/time_error.py`), here from the dt "
             "family's own runs, against the error measured (R) at each compared time.", "",
             "| dt | estimate: segment forces / profiles | measured (R) | estimate / measured |",
             "|---|---|---|---|"]
    for r in (r for r in done if r["family"] in ("dt", "bdf2") and "estimate_segment_normal" in r
              and math.isfinite(r.get("estimate_segment_normal", math.nan))):
        ratios = [r[f"estimate_{m}@{t:g}"] / best(r, f"{m}@{t:g}")
                  for t in spec.times for m in ("segment_normal", "profile")
                  if best(r, f"{m}@{t:g}") > 0]
        span = f"{min(ratios):.2f} to {max(ratios):.2f}" if ratios else "n/a"
        lines.append(f"| {r['dt']:g} {r['family']} | {pct(r['estimate_segment_normal'])} / "
                     f"{pct(r['estimate_profile'])} | {pct(best(r, 'segment_normal'))} / "
                     f"{pct(best(r, 'profile'))} | {span} |")
    return lines


def _noise_section(done) -> list[str]:
    lines = ["", "## The noise floor", ""]
    for family, what in (("rtol", "nonlinear tolerance"), ("mode", "solver mode")):
        members = [r for r in done if r["family"] == family and not r["reference"]]
        for r in members:
            lines.append(f"- {what}: rtol {r['rtol']:g}, {r['mode']} against the family's "
                         f"reference: segment forces {pct(r.get('segment_normal', math.nan))}, "
                         f"profiles {pct(r.get('profile', math.nan))}.")
    return lines


def _cheapest_section(rows) -> list[str]:
    lines = ["", "## The cheapest run reaching an error", "",
             "On the study's two lines (mesh size at the base dt, dt on the base mesh), the "
             "estimated total error: the run's own family error plus the base run's error "
             "in the other knob.", "", "| error | segment forces | profiles | segment forces "
             "away from the transition | profiles away |", "|---|---|---|---|---|"]
    totals = estimated_totals(rows)
    for level in (0.10, 0.05, 0.03, 0.02, 0.01):
        cells = []
        for measure in SUMMARY:
            fine = [r for r in totals if r[f"total_{measure}"] <= level]
            best = min(fine, key=lambda r: r["wall_s"], default=None)
            cells.append("none in the grid" if best is None else
                         f"h {best['mesh_size']:g}, P{best['degree']}, dt {best['dt']:g}"
                         f"{' BDF2' if best['family'] == 'bdf2' else ''} "
                         f"({best['wall_s']:.0f} s, {pct(best[f'total_{measure}'])})")
        lines.append(f"| {pct(level)} | " + " | ".join(cells) + " |")
    return lines


def _runs_section(rows) -> list[str]:
    lines = ["", "## Runs", "", "| family | h | P | dt | rtol | mode | dofs | steps | retries "
             "| wall s | segment forces | (R) | profiles | (R) | away (R) | transition (R) "
             "| discharged |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ref = " (reference)" if r["reference"] else ""
        if not r["completed"]:
            lines.append(f"| {r['family']} | {r['mesh_size']:g} | {r['degree']} | {r['dt']:g} | "
                         f"{r['rtol']:g} | {r['mode']} | failed | | | | | | | | | | |")
            continue
        lines.append(f"| {r['family']}{ref} | {r['mesh_size']:g} | {r['degree']} | {r['dt']:g} "
                     f"| {r['rtol']:g} | {r['mode']} | {r['dofs']} | {r['steps']} | "
                     f"{r['retries']} | {r['wall_s']:.1f} | "
                     f"{pct(r.get('segment_normal', math.nan))} | "
                     f"{pct(r.get('segment_normal_rx', math.nan))} | "
                     f"{pct(r.get('profile', math.nan))} | {pct(r.get('profile_rx', math.nan))} "
                     f"| {pct(best(r, 'segment_normal_away'))} / "
                     f"{pct(best(r, 'profile_away'))} | {pct(best(r, 'transition'))} "
                     f"| {pct(r.get('discharge', math.nan))} |")
    return lines


def _switch_section(done: list[dict]) -> list[str]:
    """The design report's switch pressure on each mesh of the h and P1 families, against
    the finest P2 run's."""
    lines = []
    members = sorted((r for r in done if r["family"] in ("h", "P1")
                      and math.isfinite(r.get("switch_pa", math.nan))),
                     key=lambda r: (-r["degree"], -r["mesh_size"]))
    finest = min((r for r in members if r["family"] == "h"), key=lambda r: r["mesh_size"],
                 default=None)
    if finest is None:
        return lines
    from hopper_fenicsx.silo.design import SWITCH_BAND
    lines += ["", "## The switch pressure against the mesh", "",
              "The design report's switch pressure (`report.md`: the largest discharge "
              f"pressure within {100 * SWITCH_BAND:g}% of the hopper's height below the "
              f"transition, without the {100 * CORNER:g}% of the wall next to the corner) over "
              "the study's output times, on each mesh.", "",
              "| h | P | switch pressure (kPa) | against the finest P2 |", "|---|---|---|---|"]
    for r in members:
        lines.append(f"| {r['mesh_size']:g} | {r['degree']} | {r['switch_pa'] / 1e3:.2f} | "
                     f"{r['switch_pa'] / finest['switch_pa'] - 1:+.1%} |")
    return lines

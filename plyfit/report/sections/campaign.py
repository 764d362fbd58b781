"""A ``plyfit campaign`` folder: conditions, the laws over temperature with the evidence that
chose them, the joint fit, held-out predictions, pressure trends, the figures and warnings
(campaign.json and the figures laws.png, joint.png, held_out.png written by the campaign)."""
from __future__ import annotations

from ..blocks import Bullets, Heading, b, note, para, runs, table
from ..text import as_list, fmt, fmt_interval, num, parameter_symbol

TITLE = "Test campaign over temperature"
FIGURES = (("laws.png", "Parameters against temperature",
            "Each parameter against 1000/T: the per-condition fits with their 95 % intervals (points) and the "
            "joint fit's law with its pointwise 95 % band (the intervals to trust)."),
           ("joint.png", "Measured against the joint model",
            "Per condition the replicate mean (±1 s.d.) per rate and the joint model (dashed)."),
           ("held_out.png", "Held-out predictions",
            "Each condition predicted by the joint fit made without it (dotted), next to the joint model fitted "
            "with it (dashed)."))
PARAMETERS = ("G_Pa", "k_min_per_s", "a", "m")


def _e_kj(v) -> str:
    x = num(v)
    return "—" if x is None else f"{x / 1e3:.4g}"


def build(ctx) -> list:
    d = ctx.folder.campaign or {}
    out = [para(b(f"{d.get('name') or 'Campaign'}. "),
                f"{len(as_list(d.get('conditions')))} conditions; base card {d.get('card') or '—'}; laws with "
                f"reference temperature {fmt(d.get('reference_temperature_C'))} °C over "
                f"{fmt_interval(d.get('temperature_range_C'))} °C at {fmt(d.get('main_normal_pressure_kPa'))} kPa. "
                f"{d.get('law_form') or ''}")]
    out += _conditions(d)
    out += _laws(d)
    out += _joint_and_held_out(d)
    out += _pressure(d)
    for name, title, caption in FIGURES:
        if name in ctx.folder.images:
            out.append(ctx.image(name.replace(".", "_"), title, caption, ctx.folder.images[name], "image/png"))
    warns = [str(w) for w in as_list(d.get("warnings"))]
    out.append(Bullets([runs(w) for w in warns], kind="warn", title="Warnings of the campaign") if warns
               else note("No warnings were recorded."))
    return out


def _conditions(d: dict) -> list:
    rows = []
    for c in as_list(d.get("conditions")):
        p = c.get("parameters") or {}
        cells = [str(c.get("label")), fmt(c.get("temperature_C")), fmt(c.get("normal_pressure_kPa")),
                 str(c.get("n_recordings")), fmt(c.get("rmse_kPa"))]
        for n in PARAMETERS:
            e = p.get(n) or {}
            cells.append(f"{fmt(e.get('value'))} {fmt_interval(e.get('ci95'))}")
        rows.append(cells)
    if not rows:
        return [note("campaign.json lists no conditions.")]
    head = ["Condition", "T [°C]", "p [kPa]", "Recordings", "RMSE [kPa]"] + [parameter_symbol(n) for n in PARAMETERS]
    return [Heading("Per-condition fits"),
            table(head, rows, caption="Each condition fitted on its own (as plyfit fit does), value and 95 % "
                  "interval; each has its fit folder under conditions/.")]


def _laws(d: dict) -> list:
    rows = []
    for n, law in (d.get("laws") or {}).items():
        ev = law.get("evidence") or {}
        z = num(ev.get("slope_z"))
        rows.append([parameter_symbol(n) if n in PARAMETERS else n, str(law.get("kind")),
                     f"{fmt(law.get('value'))} {fmt_interval(law.get('ci95'))}",
                     (f"{_e_kj(law.get('activation_energy_J_mol'))} "
                      f"[{_e_kj((law.get('activation_energy_ci95') or [None, None])[0])}, "
                      f"{_e_kj((law.get('activation_energy_ci95') or [None, None])[1])}]")
                     if law.get("kind") == "arrhenius" else "—",
                     str(ev.get("chosen_by") or "—"), "—" if z is None else f"{z:.3g}", _alternative(ev)])
    if not rows:
        return [note("No temperature laws (fewer than two temperatures at one pressure).")]
    crit = next((law.get("evidence", {}).get("criterion") for law in d["laws"].values()
                 if law.get("evidence", {}).get("criterion")), None)
    out = [Heading("Laws over temperature"),
           table(["Parameter", "Law", "Value at T_ref [95 %]", "E [kJ/mol] [95 %]", "Chosen by", "Slope z",
                  "E if Arrhenius [kJ/mol] [95 %]"], rows,
                 caption="Values and intervals from the joint fit of all conditions; the slope z is the test that "
                         "chose the kind (from the per-condition fits). The last column is the activation energy "
                         "each parameter has when every parameter is Arrhenius, whatever kind was chosen: an "
                         "interval that holds 0 says the conditions cannot tell a law from a constant.")]
    if crit:
        out.append(para(b("Criterion: "), crit))
    return out


def _alternative(ev: dict) -> str:
    alt = ev.get("arrhenius_alternative") or {}
    if alt.get("activation_energy_J_mol") is None:
        return "—"
    lo, hi = alt.get("activation_energy_ci95") or [None, None]
    return f"{_e_kj(alt['activation_energy_J_mol'])} [{_e_kj(lo)}, {_e_kj(hi)}]"


def _joint_and_held_out(d: dict) -> list:
    j = d.get("joint")
    if not j:
        return []
    out = [Heading("Joint fit and held-out predictions")]
    held = {h.get("label"): h for h in as_list(d.get("held_out"))}
    rows = []
    for c in as_list(j.get("conditions")):
        h = held.get(c.get("label")) or {}
        pred, fitted = num(h.get("rmse_kPa_predicted")), num(h.get("rmse_kPa_fitted"))
        ratio = fmt(pred / fitted) if pred is not None and fitted else "—"
        rows.append([str(c.get("label")), fmt(c.get("temperature_C")), fmt(c.get("rmse_kPa")),
                     fmt(h.get("rmse_kPa_predicted")), ratio, fmt(h.get("rmse_kPa_own_fit"))])
    out.append(table(["Condition", "T [°C]", "Joint fit RMSE [kPa]", "Predicted without it [kPa]",
                      "Predicted / fitted", "Own fit RMSE [kPa]"], rows,
                     caption=f"Joint fit: RMSE {fmt(j.get('rmse_kPa'))} kPa, "
                             f"{'converged' if j.get('converged') else 'NOT converged'}."))
    return out


def _pressure(d: dict) -> list:
    rows = []
    for r in as_list(d.get("pressure")):
        for n, p in (r.get("parameters") or {}).items():
            ci = p.get("relative_change_per_kPa_ci95")
            rows.append([fmt(r.get("temperature_C")), parameter_symbol(n),
                         " / ".join(fmt(v) for v in as_list(p.get("values"))),
                         (f"{fmt(100 * num(p.get('relative_change_per_kPa')))} "
                          f"[{fmt(100 * num(ci[0]))}, {fmt(100 * num(ci[1]))}]")
                         if num(p.get("relative_change_per_kPa")) is not None and ci else "—",
                         fmt(p.get("p_value")), "yes" if p.get("significant") else "no"])
    if not rows:
        return []
    return [Heading("Normal pressure"),
            table(["T [°C]", "Parameter", "Values (by pressure)", "Change [% per kPa] [95 %]", "p", "Significant"],
                  rows, caption="The model has no pressure dependence: the trend is reported, no law is made.")]

"""Section 7 (a diagnose folder): the verdict, baseline against final model, the rate × phase
mismatch maps, the findings with their evidence, equally good alternatives (verdict
``ambiguous``) with the test that would separate them, unexplained misfit and the effects a
refit would silently absorb."""
from __future__ import annotations

from ..analysis import after_mismatch, mismatch_map
from ..blocks import Box, Bullets, Heading, Para, b, i, note, para, runs, table
from ..text import EFFECT_TEXT, PARAMETER_INFO, VERDICT_TEXT, as_list, fmt, num, parameter_symbol, parameter_value

TITLE = "Diagnosis"
EVIDENCE_WORDS = {"delta_aic_eff": "ΔAIC with the effective sample size",
                  "delta_bic_eff": "ΔBIC with the effective sample size", "source": "source"}


def build(ctx) -> list:
    d = ctx.folder.diagnosis or {}
    verdict = d.get("verdict")
    out = [Para(runs(b(f"Verdict: {verdict or '—'}. "), VERDICT_TEXT.get(verdict, "")),
                "note" if verdict == "no_mismatch" else "warn")]
    out += _baseline_final(d)
    out += _maps(ctx, d)
    findings = [f for f in as_list(d.get("findings")) if isinstance(f, dict)]
    if findings:
        out.append(Heading("Findings (most important first)"))
    out += [_finding(k, f) for k, f in enumerate(findings, 1)]
    out += _ambiguous(d)
    out += _unexplained(d)
    out += _not_identifiable(d)
    for suffix, mime in ((".png", "image/png"), (".svg", "image/svg+xml")):
        name = f"diagnosis{suffix}"
        if name in ctx.folder.images:
            try:
                out.append(ctx.image("diagnosis_png", f"Figure of the diagnosis ({name})",
                                     "As written by plyfit diagnose: mismatch maps and overlays before and after.",
                                     ctx.folder.images[name], mime))
            except (ValueError, OSError, SyntaxError):
                ctx.analysis.notes.append(f"{name} is not a readable image; not shown.")
            if mime != "image/png" and ctx.keep_figures:
                ctx.analysis.notes.append(f"{name} is shown in the HTML report only (the PDF embeds PNG figures).")
    return out


def _baseline_final(d: dict) -> list:
    base, final = d.get("baseline") or {}, d.get("final") or {}
    if not (base or final):
        return []
    bp, fp = base.get("parameters") or {}, final.get("parameters") or {}
    rows = [["RMSE [kPa]", fmt(base.get("rmse_kPa")), fmt(final.get("rmse_kPa"))]]
    for n in dict.fromkeys(list(bp) + list(fp)):
        rows.append([f"{parameter_symbol(n)} ({n})", fmt(parameter_value(bp.get(n))), fmt(parameter_value(fp.get(n)))])
    eff = final.get("effects")
    if isinstance(eff, list):
        rows.append(["Effects added", "none", ", ".join(map(str, eff)) or "none"])
    return [table(["", "Baseline model", "Final model"], rows, caption="Baseline and final model")]


def _maps(ctx, d: dict) -> list:
    from .. import figures as rp
    maps, out = [], []
    before = mismatch_map(d.get("mismatch"))
    if before:
        maps.append(("Before: baseline model", *before))
    aft = mismatch_map(after_mismatch(d))
    if aft:
        maps.append(("After: final model", *aft))
    if maps:
        out.append(ctx.figure("mismatch", "Rate × phase mismatch map", "Standardised mean residual (measured − "
                              "model) per rate and phase, corrected for the autocorrelation of the residuals; "
                              "numbers are the mean residual in kPa, framed cells with * are significant; "
                              "a dash marks a phase that curve does not have.", rp.fig_mismatch(maps)))
        if not aft:
            out.append(note("diagnosis.json carries the mismatch map of the baseline model only; the map of "
                            "the final model is not in it (see diagnosis.png, if present, for the overlays)."))
    else:
        out.append(note("diagnosis.json has no usable rate × phase mismatch map."))
    return out


def _finding(k: int, f: dict) -> Box:
    eff = str(f.get("effect", "?"))
    blocks = [para(i("What was left out: "), EFFECT_TEXT.get(eff, "an effect outside the catalogue") + ".")]
    if f.get("explanation"):
        blocks.append(para(str(f["explanation"])))
    ps = f.get("parameters") or {}
    if isinstance(ps, dict) and ps:
        items = []
        for name, v in ps.items():
            s = f"{name} = {fmt(parameter_value(v))}"
            ci = v.get("ci95") if isinstance(v, dict) else None
            if isinstance(ci, (list, tuple)) and len(ci) == 2:
                s += f" (95 % interval {fmt(ci[0])} – {fmt(ci[1])})"
            items.append(s)
        blocks.append(para(i("Parameters: "), "; ".join(items) + "."))
    bf, af = num(f.get("rmse_kPa_before")), num(f.get("rmse_kPa_after"))
    if bf is not None and af is not None:
        imp = f" ({100 * (af - bf) / bf:+.3g} %)" if bf else ""
        blocks.append(para(i("Improvement: "), f"RMSE {fmt(bf)} → {fmt(af)} kPa{imp}."))
    ev = _evidence_words(f.get("evidence"))
    if ev:
        blocks.append(para(i("Evidence: "), ev + "."))
    return Box(f"{k}. {eff}", blocks)


def _evidence_words(ev) -> str:
    if isinstance(ev, str):
        return ev
    if not isinstance(ev, dict) or not ev:
        return ""
    items, done = [], set()
    for key, words in (("held_out_rmse", "RMSE of held-out rates"),
                       ("flagged_cells_rms_kPa", "RMS misfit of the flagged cells")):
        bf, af = num(ev.get(f"{key}_before")), num(ev.get(f"{key}_after"))
        if bf is not None and af is not None:
            items.append(f"{words} {fmt(bf)} → {fmt(af)} kPa")
            done |= {f"{key}_before", f"{key}_after"}
    cells = ev.get("cells_explained")
    if isinstance(cells, list):
        items.append(f"{len(cells)} flagged cell(s) explained")
        done.add("cells_explained")
    for k, v in ev.items():
        if k in done:
            continue
        if isinstance(v, bool):
            items.append(f"{EVIDENCE_WORDS.get(k, k.replace('_', ' '))}: {'yes' if v else 'no'}")
        elif num(v) is not None:
            items.append(f"{EVIDENCE_WORDS.get(k, k.replace('_', ' '))} = {fmt(v)}")
        elif isinstance(v, str):
            items.append(f"{EVIDENCE_WORDS.get(k, k.replace('_', ' '))}: {v}")
    return "; ".join(items)


def _ambiguous(d: dict) -> list:
    alts = [e for e in as_list(d.get("ambiguous")) if isinstance(e, dict)]
    test = d.get("separating_test")
    if not alts and not isinstance(test, str):
        return []
    out = [Heading("Equally good explanations")]
    if alts:
        rows = []
        for e in alts:
            effects = (", ".join(map(str, as_list(e.get("effects"))))
                       or (str(e["interpretation"]) if isinstance(e.get("interpretation"), str) else "")
                       or "the baseline model")
            rows.append([effects, fmt(e.get("rmse_kPa")), _evidence_words(e.get("evidence")) or "—"])
        out.append(table(["Effects", "RMSE [kPa]", "Evidence"], rows, numeric=False,
                         caption="Alternatives the recordings cannot tell apart"))
    if isinstance(test, str) and test.strip():
        out.append(para(b("A test that would separate them: "), test.strip()))
    return out


def _unexplained(d: dict) -> list:
    items = []
    for u in as_list(d.get("unexplained")):
        if not isinstance(u, dict):
            items.append(runs(str(u)))
            continue
        where = " ".join(x for x in (f"at {fmt(u['rate_mm_min'])} mm/min" if "rate_mm_min" in u else "",
                                     f"in the {u['phase']} phase" if "phase" in u else "") if x)
        txt = where or "over the recordings"
        if num(u.get("mean_residual_kPa")) is not None:
            txt += f": measured − model = {fmt(u['mean_residual_kPa'])} kPa on average"
        if num(u.get("z")) is not None:
            txt += f" (z = {fmt(u['z'], 3)})"
        rest = {k: v for k, v in u.items()
                if k not in ("rate_mm_min", "phase", "mean_residual_kPa", "z", "significant", "note")
                and isinstance(v, (int, float, str, bool))}
        if rest:
            txt += "; " + ", ".join(f"{k.replace('_', ' ')} {fmt(v) if num(v) is not None else v}"
                                    for k, v in rest.items())
        if isinstance(u.get("note"), str):
            txt += f". {u['note']}"
        items.append(runs(txt))
    return [Bullets(items, title="Unexplained structured misfit")] if items else []


def _not_identifiable(d: dict) -> list:
    items = []
    for e in as_list(d.get("not_identifiable")):
        if not isinstance(e, dict):
            continue
        eff = str(e.get("effect", "?"))
        absorbed = ", ".join(map(str, as_list(e.get("absorbed_by")))) or "the fitted parameters"
        shifts = e.get("parameter_shift_pct") or {}
        moves = "; ".join(f"{PARAMETER_INFO.get(k, (k,))[0]} by {num(v):+.3g} %" for k, v in shifts.items()
                          if num(v) is not None)
        txt = (f"{eff} ({EFFECT_TEXT.get(eff, 'an effect of the catalogue')}) is absorbed by {absorbed}: "
               f"a refit of the baseline follows it down to the noise. ")
        size = e.get("plausible_size")
        size_s = (" (" + ", ".join(f"{k} = {fmt(v)}" for k, v in size.items() if num(v) is not None) + ")"
                  if isinstance(size, dict) and size else "")
        txt += (f"Were it present at a plausible size{size_s}, the fitted values would move: {moves}." if moves
                else "The size of the bias was not reported.")
        if isinstance(e.get("note"), str):
            txt += f" ({e['note']})"
        items.append(runs(txt))
    return [Bullets(items, title="Effects the data cannot tell apart from the fitted parameters")] if items else []

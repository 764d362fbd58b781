"""The files of ``plyfit campaign DIR`` (contract of issue 11), pure functions of the result.

``DIR/campaign.json``        everything (see :func:`campaign_document`): ``conditions``,
                             ``laws``, ``joint``, ``held_out``, ``pressure``, settings, warnings
``DIR/card.campaign.yaml``   the base card at the reference temperature with a
                             ``temperature_laws:`` block (:mod:`plyfit.io.temperature_laws`)
``DIR/laws.csv``             one row per law: kind, value at T_ref with 95 % interval, E with its
                             interval, and E if Arrhenius (every parameter Arrhenius) with its interval
``DIR/conditions.csv``       one row per condition and parameter: per-condition fit and joint law
``DIR/curves.csv``           measured, joint model and held-out prediction on the fit grids
``DIR/laws.png``, ``joint.png``, ``held_out.png``   the figures (:mod:`plyfit.campaign.plots`)
``DIR/conditions/<label>/``  each condition's own fit, the files of ``plyfit fit``

Every value in campaign.json is a function of the inputs and the seed only, except
``date``, ``command`` and ``execution`` (workers, scheduler, wall times): runs with other
``--workers`` or on a cluster write the same file apart from those three keys.
"""
from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..fit.outputs import write_fit_outputs
from ..io.card import write_card
from ..io.inputs import file_sha256
from ..io.jsonio import plain as _clean
from ..fit.uncertainty import UNCERTAINTY_METHOD
from ..io.temperature_laws import card_at_temperature
from ..physics.laws import TemperatureLaw, inverse_temperature
from ..physics.model import PARAMETER_NAMES
from ..physics.viscosity import R_GAS
from .joint import energy_name
from .run import CampaignResult, JointJob, _predictor, joint_predictor

CONTRACT_KEYS = ("conditions", "laws", "joint", "held_out")
UNITS = {"G_Pa": "Pa", "k_min_per_s": "1/s", "a": "(1/s)/(mm/s)^m", "m": "-", "tau_c2_Pa": "Pa",
         "tau_y_Pa": "Pa"}
LAW_FORM = ("constant: p = value; arrhenius: p(T) = value * exp(-(E/R) (1/T - 1/T_ref)), T in K, "
            "R = 8.314 J/mol/K (rate convention: E > 0 rises with temperature)")


def _param_row(res, name: str) -> dict:
    ci = res.ci95.get(name)
    return {"value": res.values[name], "stderr": res.stderr.get(name),
            "ci95": list(ci) if ci is not None else None, "ci95_method": res.ci95_method.get(name),
            "ci95_open": list(res.ci95_open.get(name, (False, False))),
            "free": name in res.free, "at_bound": res.at_bound.get(name, False),
            "identifiable": res.identifiable.get(name, True)}


def joint_laws(out: CampaignResult) -> dict[str, TemperatureLaw]:
    """The laws of the joint fit (values at T_ref and E)."""
    if out.joint is None:
        return {}
    v = out.joint["result"].values
    laws = {}
    for n, start in out.laws.items():
        if start.kind == "arrhenius":
            laws[n] = TemperatureLaw("arrhenius", v[n], out.reference_temperature_C, v[energy_name(n)])
        else:
            laws[n] = TemperatureLaw("constant", v[n], out.reference_temperature_C)
    return laws


def law_band(out: CampaignResult, name: str, temperatures_C) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joint law of ``name`` at ``temperatures_C`` with a pointwise 95 % Wald band
    (delta method on the joint covariance, log scale)."""
    jr = out.joint["result"]
    law = joint_laws(out)[name]
    t = np.asarray(temperatures_C, float)
    y = np.array([law.at(x) for x in t])
    cov = jr.covariance_x
    if cov is None:
        return y, np.full_like(y, np.nan), np.full_like(y, np.nan)
    q = float(jr.settings.get("t_quantile", 1.96))
    i = jr.free.index(name)
    dx = np.array([inverse_temperature(x) - inverse_temperature(out.reference_temperature_C) for x in t])
    var = np.full_like(y, cov[i, i])
    if law.kind == "arrhenius":
        j = jr.free.index(energy_name(name))
        g = -dx / R_GAS     # d ln p / d E
        var = cov[i, i] + g * g * cov[j, j] + 2 * g * cov[i, j]
    sd = np.sqrt(np.maximum(var, 0.0))
    return y, y * np.exp(-q * sd), y * np.exp(q * sd)


def laws_section(out: CampaignResult) -> dict:
    jr = out.joint["result"] if out.joint else None
    laws = {}
    for n, law in joint_laws(out).items():
        row = {"kind": law.kind, "reference_temperature_C": out.reference_temperature_C,
               "value": law.value, "ci95": list(jr.ci95[n]) if jr.ci95.get(n) else None,
               "ci95_open": list(jr.ci95_open.get(n, (False, False))), "unit": UNITS[n], "fitted": True}
        if law.kind == "arrhenius":
            e = energy_name(n)
            row["activation_energy_J_mol"] = law.activation_energy_J_mol
            row["activation_energy_ci95"] = list(jr.ci95[e]) if jr.ci95.get(e) else None
            row["activation_energy_ci95_open"] = list(jr.ci95_open.get(e, (False, False)))
        row["evidence"] = out.evidence[n]
        laws[n] = row
    for n, m in out.material_laws.items():
        law = m["law"]
        row = {"kind": law.kind, "reference_temperature_C": law.reference_temperature_C, "value": law.value,
               "ci95": None, "unit": UNITS[n], "fitted": False, "evidence": {"chosen_by": m["chosen_by"]}}
        if law.kind == "arrhenius":
            row["activation_energy_J_mol"] = law.activation_energy_J_mol
            row["activation_energy_ci95"] = None
        laws[n] = row
    return laws


def joint_section(out: CampaignResult) -> dict | None:
    if out.joint is None:
        return None
    jr = out.joint["result"]
    specs = {s.name: s for s in jr.specs}
    params = {n: {**_param_row(jr, n), "unit": specs[n].unit, "lower": specs[n].lower, "upper": specs[n].upper,
                  "log_scale": specs[n].log} for n in jr.names}
    offs = np.cumsum([0] + [len(out.recordings[i]) for i in out.series])
    per = []
    laws = joint_laws(out)
    for k, ci in enumerate(out.series):
        c = out.campaign.conditions[ci]
        res = [jr.residual_kPa[i] for i in range(offs[k], offs[k + 1]) if jr.residual_kPa[i] is not None]
        rmse = float(math.sqrt(np.mean(np.concatenate(res) ** 2))) if res else None
        vals = {n: (laws[n].at(c.temperature_C) if n in laws else getattr(c.card.parameters, n))
                for n in PARAMETER_NAMES}
        per.append({"label": c.label, "temperature_C": c.temperature_C, "rmse_kPa": rmse, "parameters": vals})
    corr = jr.correlation
    return {"parameters": params, "law_form": LAW_FORM,
            "correlation": {"names": list(jr.free), "matrix": corr.tolist() if corr is not None else None},
            "rmse_kPa": jr.rmse_kPa, "weighted_rmse_kPa": jr.weighted_rmse_kPa, "conditions": per,
            "converged": jr.converged, "message": jr.message, "n_points": jr.n_points, "n_eff": jr.n_eff,
            "n_evaluations": jr.n_evaluations, "uncertainty_method": UNCERTAINTY_METHOD,
            "warnings": list(jr.warnings)}


def conditions_section(out: CampaignResult) -> list[dict]:
    rows = []
    for ci, (c, res) in enumerate(zip(out.campaign.conditions, out.condition_results)):
        rows.append({
            "label": c.label, "temperature_C": c.temperature_C, "normal_pressure_kPa": c.normal_pressure_kPa,
            "n_recordings": len(out.recordings[ci]),
            "recordings": [{"file": r.source, "sha256": r.sha256, "rate_mm_min": r.rate_mm_min}
                           for r in out.recordings[ci]],
            "overrides": dict(c.overrides), "tau_c2_Pa": c.card.material.tau_c2_Pa,
            "tau_y_Pa": c.card.material.tau_y_Pa, "eta0_Pa_s": c.card.material.viscosity.eta0_Pa_s,
            "parameters": {n: _param_row(res, n) for n in res.names},
            "rmse_kPa": res.rmse_kPa, "converged": res.converged, "n_eff": res.n_eff,
            "in_temperature_laws": ci in out.series, "folder": f"conditions/{c.label}"})
    return rows


def campaign_document(out: CampaignResult, *, command: str | None = None, date: str | None = None,
                      execution: dict | None = None) -> dict:
    """The content of campaign.json (module docstring)."""
    camp = out.campaign
    held = [{k: v for k, v in h.items() if k != "predicted_kPa"} for h in out.held_out]
    temps = [camp.conditions[i].temperature_C for i in out.series]
    doc = {
        "plyfit_version": __version__, "command": command,
        "date": date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "name": camp.name, "campaign_file": str(camp.path), "campaign_sha256": file_sha256(camp.path),
        "card": str(camp.card_path), "card_sha256": file_sha256(camp.card_path),
        "material": camp.card.name,
        "reference_temperature_C": out.reference_temperature_C,
        "temperature_range_C": [min(temps), max(temps)] if temps else None,
        "main_normal_pressure_kPa": out.main_pressure_kPa,
        "conditions": conditions_section(out),
        "laws": laws_section(out),
        "law_form": LAW_FORM,
        "joint": joint_section(out),
        "held_out": held,
        "pressure": out.pressure,
        "settings": {k: v for k, v in out.settings.items()},
        "execution": execution or {},
        "warnings": list(out.warnings),
    }
    return _clean(doc)


def campaign_card(out: CampaignResult, *, command: str | None = None,
                  date: str | None = None) -> tuple | None:
    """card.campaign.yaml's card and provenance block: the base card at T_ref with the
    temperature_laws block (validated by reading it back through the card loader)."""
    if out.joint is None:
        return None
    camp = out.campaign
    temps = [camp.conditions[i].temperature_C for i in out.series]
    block = {"range_C": [min(temps), max(temps)],
             "source": f"plyfit campaign {camp.path} (campaign.json)"}
    for n, law in joint_laws(out).items():
        block[n] = law.as_dict()
    for n, m in out.material_laws.items():
        block[n] = m["law"].as_dict()
    changes = {"temperature_laws": block}
    if out.main_pressure_kPa is not None:
        changes["test.normal_pressure_kPa"] = out.main_pressure_kPa
    card = card_at_temperature(camp.card, out.reference_temperature_C, changes=changes)
    prov = _clean({"plyfit_version": __version__, "created": date, "command": command,
                   "campaign": {"file": str(camp.path), "sha256": file_sha256(camp.path)},
                   "card": {"file": str(camp.card_path), "sha256": file_sha256(camp.card_path)},
                   "seed": out.settings.get("seed"), "campaign_json": "campaign.json"})
    return card, prov


def laws_csv(doc: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["parameter", "kind", "reference_temperature_C", "value", "ci95_low", "ci95_high",
                "activation_energy_J_mol", "E_ci95_low", "E_ci95_high", "chosen_by", "unit",
                "E_if_arrhenius_J_mol", "E_if_arrhenius_ci95_low", "E_if_arrhenius_ci95_high"])
    for n, row in doc["laws"].items():
        ci = row.get("ci95") or [None, None]
        eci = row.get("activation_energy_ci95") or [None, None]
        alt = row["evidence"].get("arrhenius_alternative") or {}
        aci = alt.get("activation_energy_ci95") or [None, None]
        w.writerow([n, row["kind"], _g(row["reference_temperature_C"]), _g(row["value"]), _g(ci[0]), _g(ci[1]),
                    _g(row.get("activation_energy_J_mol")), _g(eci[0]), _g(eci[1]),
                    row["evidence"]["chosen_by"], row["unit"],
                    _g(alt.get("activation_energy_J_mol")), _g(aci[0]), _g(aci[1])])
    return buf.getvalue()


def conditions_csv(doc: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["label", "temperature_C", "normal_pressure_kPa", "parameter", "value", "ci95_low",
                "ci95_high", "joint_law_value", "rmse_kPa", "joint_rmse_kPa"])
    joint = {c["label"]: c for c in (doc["joint"] or {}).get("conditions", [])}
    for c in doc["conditions"]:
        for n, p in c["parameters"].items():
            ci = p["ci95"] or [None, None]
            j = joint.get(c["label"])
            w.writerow([c["label"], _g(c["temperature_C"]), _g(c["normal_pressure_kPa"]), n, _g(p["value"]),
                        _g(ci[0]), _g(ci[1]), _g(j["parameters"][n]) if j else "", _g(c["rmse_kPa"]),
                        _g(j["rmse_kPa"]) if j else ""])
    return buf.getvalue()


def curves_csv(out: CampaignResult, joint_pred) -> str:
    """Measured, joint model and held-out prediction per bin of every recording of the series."""
    buf = io.StringIO()
    buf.write("condition,temperature_C,file,rate_mm_min,displacement_mm,measured_kPa,joint_model_kPa,"
              "held_out_prediction_kPa\n")
    jr = out.joint["result"]
    held = {h["label"]: h for h in out.held_out}
    for k, ci in enumerate(out.series):
        c = out.campaign.conditions[ci]
        pred = (held.get(c.label) or {}).get("predicted_kPa")
        for j in range(len(out.recordings[ci])):
            i = joint_pred.offsets[k] + j
            g, rec = joint_pred.grids[i], joint_pred.recordings[i]
            model = jr.model_kPa[i]
            meas = model + jr.residual_kPa[i] if model is not None else g.measured_kPa
            name = rec.source.replace('"', "'")
            name = f'"{name}"' if "," in name else name
            for b in range(g.n_points):
                mv = "" if model is None else f"{model[b]:.6f}"
                hv = "" if pred is None else f"{pred[j][b]:.6f}"
                buf.write(f"{c.label},{c.temperature_C:g},{name},{rec.rate_mm_min:g},{g.displacement_mm[b]:.6f},"
                          f"{meas[b]:.6f},{mv},{hv}\n")
    return buf.getvalue()


def _g(v) -> str:
    return "" if v is None else (f"{v:.8g}" if isinstance(v, float) else str(v))


def write_campaign_outputs(stage: Path, out: CampaignResult, *, target: Path, command: str | None = None,
                           execution: dict | None = None, plots: bool = True) -> dict:
    """Write every file into ``stage`` (an :class:`~plyfit.io.outputs.OutputDir` staging folder);
    ``target`` is the final folder (relative paths in the cards). Returns campaign.json."""
    stage, target = Path(stage), Path(target)
    date = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    camp, s = out.campaign, out.settings
    for ci, (c, res) in enumerate(zip(camp.conditions, out.condition_results)):
        sub = stage / "conditions" / c.label
        sub.mkdir(parents=True)
        write_fit_outputs(sub, res, _predictor(c.card, out.recordings[ci], s), card_path=str(camp.card_path),
                          target=target / "conditions" / c.label,
                          command=f"{command} [condition {c.label}]" if command else None, plots=plots)
    doc = campaign_document(out, command=command, date=date, execution=execution)
    (stage / "campaign.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    (stage / "conditions.csv").write_text(conditions_csv(doc), encoding="utf-8")
    if out.joint is not None:
        (stage / "laws.csv").write_text(laws_csv(doc), encoding="utf-8")
        card, prov = campaign_card(out, command=command, date=date)
        write_card(card, stage, "card.campaign.yaml", provenance=prov, relative_to=target)
        jp = joint_predictor(JointJob([camp.conditions[i].card for i in out.series],
                                      [out.recordings[i] for i in out.series],
                                      [camp.conditions[i].temperature_C for i in out.series], out.laws,
                                      s["free"], out.reference_temperature_C, s))
        (stage / "curves.csv").write_text(curves_csv(out, jp), encoding="utf-8")
        if plots:
            from .plots import plot_held_out, plot_joint, plot_laws
            plot_laws(out, stage / "laws.png")
            plot_joint(out, jp, stage / "joint.png")
            if out.held_out:
                plot_held_out(out, jp, stage / "held_out.png")
    return doc

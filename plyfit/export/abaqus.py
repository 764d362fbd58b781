"""``--format abaqus``: an Abaqus/Explicit VFRICTION user subroutine (fixed-form Fortran).

The argument list and array shapes are those of the public Abaqus documentation of
VFRICTION (and public VFRICTION examples): state(nStates, nNodState, nBlock) per contact
point, dSlipFric(nDir, nBlock) the incremental slip in global coordinates, fTangential
(nFricDir, nBlock) the friction force in the local directions t1 = slip direction
(dircosSl) and t2 = n x t1, which must lie between zero and minus fStickForce along t1.
The routine carries the law of :mod:`plyfit.physics.law` (same equations and state layout)
plus an in-plane frame vector per contact point; it is compile- and driver-tested with a
stub vaba_param.inc, not run inside Abaqus.
"""
from __future__ import annotations

from pathlib import Path

from ..physics.law import KELVIN, R_GAS_J_MOL_K
from .common import (ExportModel, comment_block, f_double, header_lines, taylor_rule_lines,
                     taylor_thresholds, template)

FILE = "vfriction_plyfit.f"
FRAME_STATES = 3


# which orders the kernel takes where (below the rule's derivation in the generated source)
_TAYLOR_USE = """This routine, per segment: the kinetic step of order 2, 3 or 4 where
x <= x_2, x_3, x_4 (xtay2, xtay3, xtay4), Sylvester's formula above x_4;
the relaxation exp(-dt/lambda) of order 4 where dt/lambda <= x_4, else exp."""


def n_states(model: ExportModel) -> int:
    """DEPVAR of *FRICTION, USER: the law's state plus the frame vector a1 (3)."""
    return model.state_size + FRAME_STATES


def keywords(model: ExportModel) -> list[str]:
    """The input-file lines the routine needs (general contact; VFRICTION needs it)."""
    return [
        "*SURFACE INTERACTION, NAME=PLYFIT_PLY_PLY",
        f"*FRICTION, USER, DEPVAR={n_states(model)}, PROPERTIES=3",
        " 1.0, 1.0e-6, 0.0",
        "** props: mm per model length unit, model stress unit per Pa, offset of the",
        "** model temperature to C (1.0, 1.0e-6, 0.0 for a mm-N-MPa-s-C model)",
        "*CONTACT",
        "*CONTACT INCLUSIONS, ALL EXTERIOR",
        "*CONTACT PROPERTY ASSIGNMENT",
        " <ply surface 1>, <ply surface 2>, PLYFIT_PLY_PLY",
    ]


def _header(model: ExportModel) -> str:
    lines = header_lines(model, "Abaqus/Explicit VFRICTION, Fortran") + [
        "",
        f"Abaqus: nStates (DEPVAR) = {n_states(model)}: the law's {model.state_size} doubles, then",
        "  the in-plane frame vector a1 (3, global) of the contact point. Input-file keywords:",
    ] + ["  " + k for k in keywords(model)] + [
        "Abaqus/Explicit in double precision (double=both) keeps the state accurate.",
        "Per contact point: dSlipFric (global) -> slip in the frame (a1, a2 = n x a1), a1 kept",
        "  in the state and projected onto the tangent plane of each increment (it follows the",
        "  surface normal, not a spin about it); the 2D law step; force = traction x areaCont;",
        "  fTangential(1) = force along t1 = dircosSl, clamped to [-fStickForce, 0] as the",
        "  interface requires (a stored stress pushing along the slip after a reversal is held",
        "  at zero until it relaxes; the law's state is not affected), fTangential(2) along",
        "  n x t1 with the magnitude kept <= fStickForce; without slip |force| <= fStickForce.",
        "  Planar models (nDir = 2): the 1D law along the tangent (-n2, n1). Edge contact:",
        "  the state of the first of the nNodState sets is used. The temperature is",
        "  tempSlv + props(3)" + (" (used: the card has an Arrhenius shift)." if model.constants.has_temperature_shift
                                  else " (not used: the card has no Arrhenius shift)."),
        "Compile- and driver-tested (gfortran, stub vaba_param.inc), not run inside Abaqus.",
    ]
    return comment_block(lines, "c ")


def _data(name: str, values) -> str:
    items = [f_double(v) for v in values]
    body = ",\n".join(f"     *  {x}" for x in items)
    return f"      data {name} /\n{body} /"


def render(model: ExportModel) -> str:
    c = model.constants
    t_shift = ""
    if c.has_temperature_shift:
        t_shift = (f"         if (nTemp .gt. 0) aT = exp({f_double(c.activation_energy_J_mol / R_GAS_J_MOL_K)}\n"
                   f"     *      * (1.0d0 / (tempSlv(k) + toff + 273.15d0)\n"
                   f"     *      - {f_double(1.0 / (c.temperature_C + KELVIN))}))")
    values = dict(
        HEADER=_header(model), STATE_SIZE=str(model.state_size), N_STATES=str(n_states(model)),
        N_SEG=str(c.n_segments), T_SHIFT=t_shift,
        G_PA=f_double(c.G_Pa), K_MIN=f_double(c.k_min_per_s), A=f_double(c.a), M=f_double(c.m),
        ETA0=f_double(c.eta0_Pa_s), TAU_STAR=f_double(c.tau_star_Pa), ONE_MINUS_N=f_double(1.0 - c.n),
        TAU_C2=f_double(c.tau_c2_Pa), TAU_Y=f_double(c.tau_y_Pa), GDOT_C=f_double(c.gdot_c_per_s),
        IMMEDIATE="1" if c.slip_onset == "immediate" else "0",
        DATA=_data("vinvh", [1.0 / h for h in c.h_m]) + "\n" + _data("wgt", c.weight),
        TAYLOR_RULE=comment_block(taylor_rule_lines(_TAYLOR_USE), "c     "),
        **{f"TAYLOR_X{k}": f_double(x) for k, x in taylor_thresholds().items()})
    return template("vfriction_plyfit.f.tmpl").substitute(values)


def write(model: ExportModel, stage: Path) -> list[str]:
    (Path(stage) / FILE).write_text(render(model), encoding="utf-8")
    return [FILE]

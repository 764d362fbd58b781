"""``--format c``: plyfit_law.h and plyfit_law.c, C99, libm only, no global mutable state.

The kernel is the law of :mod:`plyfit.physics.law` (same equations, same state layout) with
the card's constants generated into the file. Contract (issue 10)::

    int    plyfit_law_state_size(void);
    void   plyfit_law_init(double *state);
    double plyfit_law_step(double *state, double dt_s, double slip_increment_mm);
    void   plyfit_law_step_2d(double *state, double dt_s, const double slip_increment_mm[2],
                              double traction_Pa[2]);
    int    plyfit_law_segments(void);
    double plyfit_law_step_T(double *state, double dt_s, double slip_mm, double T_C);
           (and plyfit_law_step_2d_T) only where the card has a temperature shift.
"""
from __future__ import annotations

import math
from pathlib import Path

from .common import ExportModel, c_double, comment_block, header_lines, taylor_rule_lines, taylor_thresholds, template

FILES = ("plyfit_law.h", "plyfit_law.c")

# which orders the kernel takes where (below the rule's derivation in the generated source)
_TAYLOR_USE = """This kernel: the kinetic step of order 3 where every lane of a vector has x <= x_3
(TAYLOR_X3), order 4 where x <= x_4 (TAYLOR_X4), Sylvester's formula in the lanes above x_4;
the relaxation exp(-dt/lambda) of order 4 where every lane has dt/lambda <= x_4, else exp."""

_T_PROTOTYPES = """double plyfit_law_step_T(double *state, double dt_s, double slip_mm, double T_C);
       /* as plyfit_law_step at contact temperature T_C [C] (Arrhenius shift of eta0) */
void   plyfit_law_step_2d_T(double *state, double dt_s, const double slip_increment_mm[2],
                            double T_C, double traction_Pa[2]);"""

_T_CONSTANTS = """static const double E_OVER_R_K = ${E_OVER_R};        /* activation energy / R [K] */
static const double INV_T_CARD_K = ${INV_T_CARD};      /* 1 / (T_card + 273.15) [1/K] */"""

_T_FUNCTIONS = """
/* Arrhenius shift of eta0 at the contact temperature (eta0(T) = a_T eta0(T_card)). */
static double shift_factor(double T_C)
{
    return exp(E_OVER_R_K * (1.0 / (T_C + 273.15) - INV_T_CARD_K));
}

double plyfit_law_step_T(double *state, double dt_s, double slip_mm, double T_C)
{
    double out[2];
    advance(state, dt_s, slip_mm, 0.0, 0, shift_factor(T_C), out);
    return out[0];
}

void plyfit_law_step_2d_T(double *state, double dt_s, const double slip_increment_mm[2],
                          double T_C, double traction_Pa[2])
{
    double out[2];
    advance(state, dt_s, slip_increment_mm[0], slip_increment_mm[1], 1, shift_factor(T_C), out);
    traction_Pa[0] = -out[0];
    traction_Pa[1] = -out[1];
}
"""


def _array(values) -> str:
    items = [c_double(v) for v in values]
    return "\n".join("    " + ", ".join(items[i:i + 4]) + ("," if i + 4 < len(items) else "")
                     for i in range(0, len(items), 4))


def render(model: ExportModel) -> dict[str, str]:
    """File name -> text of the two C files."""
    from string import Template
    from ..physics.law import KELVIN, R_GAS_J_MOL_K
    c = model.constants
    head = comment_block(header_lines(model, "C99"), " * ")
    has_t = c.has_temperature_shift
    t_consts = ""
    if has_t:
        t_consts = Template(_T_CONSTANTS).substitute(
            E_OVER_R=c_double(c.activation_energy_J_mol / R_GAS_J_MOL_K),
            INV_T_CARD=c_double(1.0 / (c.temperature_C + KELVIN))) + "\n"
    inv_c = [1.0 / (1.0 + (i + 0.5) / 64) for i in range(64)]    # rate_power's 1/c_i, as rounded
    taylor = taylor_thresholds()
    values = dict(
        EXP2_J64=_array(2.0 ** (j / 64) for j in range(64)),
        RP_INVC=_array(inv_c), RP_LOG2C=_array(-math.log2(v) for v in inv_c),
        HEADER=head, N_SEG=str(c.n_segments), STATE_SIZE=str(model.state_size),
        HAS_T="1" if has_t else "0", T_PROTOTYPES=_T_PROTOTYPES if has_t else "",
        INV_H=_array(1.0 / h for h in c.h_m), WEIGHT=_array(c.weight),
        G_PA=c_double(c.G_Pa), K_MIN=c_double(c.k_min_per_s), A=c_double(c.a), M=c_double(c.m),
        ETA0=c_double(c.eta0_Pa_s), TAU_STAR=c_double(c.tau_star_Pa), ONE_MINUS_N=c_double(1.0 - c.n),
        TAU_C2=c_double(c.tau_c2_Pa), TAU_Y=c_double(c.tau_y_Pa), GDOT_C=c_double(c.gdot_c_per_s),
        IMMEDIATE="1" if c.slip_onset == "immediate" else "0",
        T_CONSTANTS=t_consts, T_FUNCTIONS=_T_FUNCTIONS if has_t else "",
        TAYLOR_RULE=comment_block(taylor_rule_lines(_TAYLOR_USE), " * "),
        TAYLOR_X3=c_double(taylor[3]), TAYLOR_X4=c_double(taylor[4]))
    return {"plyfit_law.h": template("plyfit_law.h.tmpl").substitute(values),
            "plyfit_law.c": template("plyfit_law.c.tmpl").substitute(values)}


def write(model: ExportModel, stage: Path) -> list[str]:
    files = render(model)
    for name, text in files.items():
        (Path(stage) / name).write_text(text, encoding="utf-8")
    return list(files)

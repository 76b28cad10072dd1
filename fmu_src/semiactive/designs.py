"""The catalogue of the controller designs: one entry per design, the one place a design is named.

Each entry says what the design is (`Design.kind`), how it is built (the synthesis variant
of a matrix design, the `semiactive.simple_laws` factory of a law), its tuning parameters,
and how the harness shows it (label, line style). `semiactive.domain`'s ``DESIGNS``,
``MATRIX_DESIGNS`` and ``LAW_DESIGNS`` are read from it. Adding a law is one entry here
plus its code in `semiactive.simple_laws` (its factory and its ``PARAMETERS`` entries).

Standard library only: the module ships inside the controller FMU, whose ``semiactive``
package must not need the harness or matplotlib. A line style is therefore a plain dict
of matplotlib ``Line2D`` keywords (``color``, ``linestyle``, ``lw``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: The kinds of design: passive damping, an H-infinity controller run from matrices shipped
#: with the FMU (``resources/controllers/NAME.npz``), a control law in the FMU's code.
KINDS = ("passive", "matrix", "law")


@dataclass(frozen=True)
class Design:
    """One controller design.

    Attributes
    ----------
    name : str
        The scenario's ``design`` value.
    label : str
        Its name in figures and tables.
    kind : str
        One of `KINDS`.
    style : dict or None
        Matplotlib line keywords of its curves; None: not drawn in the comparison's
        figures (the reduced designs lie within 1 % of their full ones and would hide them).
    suspension_model : bool or None
        A matrix design: synthesised on the design model with the suspension's toe/scuff
        side forces (paper Table 2, `semiactive.synthesis.DESIGNS`) or without; else None.
    reduced_from : str or None
        A reduced matrix design: the full design it is the balanced truncation of
        (`semiactive.balanced_truncation.REDUCED`); else None.
    law : str or None
        A law: the `semiactive.simple_laws` function that builds its runtime from the damper
        range, the step and its ``parameters``; else None.
    parameters : tuple of str
        Its tuning parameters, keys of `semiactive.simple_laws.PARAMETERS` (controller FMU
        parameters of the same name).
    """

    name: str
    label: str
    kind: str
    style: dict | None = None
    suspension_model: bool | None = None
    reduced_from: str | None = None
    law: str | None = None
    parameters: tuple[str, ...] = field(default=())

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"design {self.name!r}: kind = {self.kind!r}; allowed: {', '.join(KINDS)}")
        if (self.kind == "matrix") != (self.suspension_model is not None):
            raise ValueError(f"design {self.name!r}: suspension_model is given for matrix designs only")
        if (self.kind == "law") != (self.law is not None):
            raise ValueError(f"design {self.name!r}: law is given for law designs only")


#: The designs in the order the harness runs and lists them: passive, the matrix designs,
#: the laws. The line styles keep designs lying on top of each other visible: the later
#: ones are drawn over the earlier ones with gaps (dashed, dotted).
CATALOGUE = (
    Design("passive", "passive (non control)", "passive",
           style={"color": "black", "linestyle": "-", "lw": 1.1}),
    Design("hinf_susp", "H∞ with susp. model", "matrix", suspension_model=True,
           style={"color": "tab:red", "linestyle": "--", "lw": 1.1}),
    Design("hinf_nosusp", "H∞ without susp. model", "matrix", suspension_model=False,
           style={"color": "tab:blue", "linestyle": ":", "lw": 1.4}),
    Design("hinf_susp_reduced", "H∞ with susp. model, reduced order", "matrix", suspension_model=True,
           reduced_from="hinf_susp"),
    Design("hinf_nosusp_reduced", "H∞ without susp. model, reduced order", "matrix", suspension_model=False,
           reduced_from="hinf_nosusp"),
    Design("skyhook", "skyhook (simple law)", "law", law="skyhook", parameters=("zeta_sky",),
           style={"color": "tab:green", "linestyle": "-.", "lw": 0.9}),
    Design("sh_add", "SH-ADD (simple law)", "law", law="sh_add", parameters=("f_cross",),
           style={"color": "tab:orange", "linestyle": (0, (5, 2, 1, 2, 1, 2)), "lw": 0.9}),
)
#: The entries by name.
BY_NAME = {d.name: d for d in CATALOGUE}
#: The paper's two designs (Sec. 4.2), whose claims the comparison checks.
PAPER_DESIGNS = ("hinf_susp", "hinf_nosusp")


def names(kind: str | None = None) -> tuple[str, ...]:
    """The names of the designs of ``kind`` (all if None), in catalogue order."""
    return tuple(d.name for d in CATALOGUE if kind is None or d.kind == kind)


#: Label per design (figures, tables).
LABELS = {d.name: d.label for d in CATALOGUE}
#: Line style per drawn design, in catalogue order (the designs the figures draw).
STYLES = {d.name: d.style for d in CATALOGUE if d.style is not None}

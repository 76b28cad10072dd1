"""Parameters of the vehicle, its suspension characteristics and the semi-active dampers.

Every field carries its unit and its source: a table or equation of the paper
("Semi-Active Suspension Control Considering Lateral Vehicle Dynamics Due to Road
Input") or a decision recorded in ``docs/model.md`` (cited as "model.md §N").
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from .domain import DEFAULT_SPEED


def _param(default, unit: str, description: str, range: tuple[float, float] | None = None):
    """A dataclass field carrying its unit, description (with its source) and plausible
    range (`check_plant_params`, declared as min/max in the plant FMU) as metadata."""
    return field(default=default, metadata={"unit": unit, "description": description, "range": range})


def range_problem(name: str, value, lo: float, hi: float, unit: str = "") -> str:
    """'' if ``value`` is a finite number in [lo, hi]; else the message naming the
    parameter, its value and the allowed range (the one wording of every FMU)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and lo <= value <= hi:
        return ""                                   # NaN fails both comparisons
    return f"{name} = {value!r} is not allowed: a finite number in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}"


@dataclass(frozen=True)
class VehicleParams:
    """Full-vehicle body, wheel and geometry parameters (paper Table 1)."""

    M_b: float = _param(1900.0, "kg", "sprung (body) mass, Table 1", range=(50.0, 1e5))
    M_t: float = _param(50.0, "kg", "unsprung mass of one wheel, Table 1", range=(1.0, 5000.0))
    I_r: float = _param(600.0, "kg.m2", "body roll inertia, Table 1", range=(1.0, 1e6))
    I_p: float = _param(3000.0, "kg.m2", "body pitch inertia, Table 1", range=(1.0, 1e6))
    I_y: float = _param(3200.0, "kg.m2", "yaw inertia, Table 1", range=(1.0, 1e6))
    K_f: float = _param(33e3, "N/m", "front suspension spring rate per wheel, Table 1", range=(100.0, 1e7))
    K_r: float = _param(31e3, "N/m", "rear suspension spring rate per wheel, Table 1", range=(100.0, 1e7))
    K_t: float = _param(260e3, "N/m", "tire vertical stiffness, Table 1", range=(1000.0, 1e8))
    l_f: float = _param(1.34, "m", "CoG to front axle, Table 1", range=(0.1, 10.0))
    l_r: float = _param(1.46, "m", "CoG to rear axle, Table 1", range=(0.1, 10.0))
    T_f: float = _param(1.50, "m", "front track, Table 1", range=(0.1, 5.0))
    T_r: float = _param(1.50, "m", "rear track, Table 1", range=(0.1, 5.0))
    H_r: float = _param(0.45, "m", "roll centre to CoG distance, Table 1 'h_r' (model.md §3)",
                        range=(-5.0, 5.0))
    H_p: float = _param(0.53, "m", "pitch centre to CoG distance, Table 1 'h_p' (model.md §3)",
                        range=(-5.0, 5.0))
    h_cg: float = _param(0.53, "m", "CoG height above ground; pitch centre at ground, so = H_p (model.md §3)",
                         range=(0.0, 5.0))
    h_rf: float = _param(0.062, "m", "front roll-centre height; Table 1 prints 0.62, a misprint (model.md §3)",
                         range=(-2.0, 5.0))
    h_rr: float = _param(0.11, "m", "rear roll-centre height, Table 1", range=(-2.0, 5.0))
    g: float = _param(9.81, "m/s2", "gravitational acceleration", range=(0.0, 100.0))

    @property
    def wheelbase(self) -> float:
        """m, L = l_f + l_r: the front-to-rear road delay is L / V (paper Eq. 7)."""
        return self.l_f + self.l_r

    @property
    def corner_body_masses(self) -> tuple[float, float, float, float]:
        """kg, the body mass each corner carries (1 FL, 2 FR, 3 RL, 4 RR): the lever rule
        about the CoG (l_f, l_r), half per wheel (the CoG on the centre line)."""
        front, rear = self.M_b * self.l_r / (2.0 * self.wheelbase), self.M_b * self.l_f / (2.0 * self.wheelbase)
        return (front, front, rear, rear)

    @property
    def total_mass(self) -> float:
        """kg, m = M_b + 4 M_t, the mass of the lateral equation (paper Eq. 1)."""
        return self.M_b + 4.0 * self.M_t

    @property
    def G_m(self) -> float:
        """Sprung-mass share of the lateral force in the roll equation, M_b / m (model.md §3)."""
        return self.M_b / self.total_mass


@dataclass(frozen=True)
class SuspensionParams:
    """Suspension characteristics that turn stroke and side force into tire slip (Table 3)."""

    K_sf: float = _param(0.13, "rad/m", "front toe change per stroke, Table 3 / Table 2 (A)",
                         range=(-10.0, 10.0))
    K_sr: float = _param(0.13, "rad/m", "rear toe change per stroke, Table 3 / Table 2 (A)",
                         range=(-10.0, 10.0))
    K_Cf: float = _param(77000.0, "N/rad", "front cornering stiffness per tire, Table 3", range=(100.0, 1e7))
    K_Cr: float = _param(71000.0, "N/rad", "rear cornering stiffness per tire, Table 3", range=(100.0, 1e7))
    K_SFf: float = _param(8.0e-6, "rad/N", "front compliance steer per side force, Table 3 / Table 2 (C)",
                          range=(-1e-3, 1e-3))
    K_SFr: float = _param(1.0e-6, "rad/N", "rear compliance steer per side force, Table 3 / Table 2 (C)",
                          range=(-1e-3, 1e-3))
    K_PFf: float = _param(6.7e-6, "m/N", "front scuff per side force, Table 3 / Table 2 (D)",
                          range=(1e-9, 0.01))
    K_PFr: float = _param(6.7e-6, "m/N", "rear scuff per side force, Table 3 / Table 2 (D)",
                          range=(1e-9, 0.01))
    compliance_sign: float = _param(
        1.0, "", "sign s in K'_C = K_C/(1 + s K_C K_SF) and in T of Eq. 5: +1 compliance "
        "reduces cornering stiffness (model.md §2), -1 Eq. 4 as printed", range=(-1.0, 1.0))

    def equivalent_cornering_stiffness(self) -> tuple[float, float]:
        """N/rad, (K'_Cf, K'_Cr) per tire, paper Eq. 4 with the sign of model.md §2."""
        return (self.K_Cf / (1.0 + self.compliance_sign * self.K_Cf * self.K_SFf),
                self.K_Cr / (1.0 + self.compliance_sign * self.K_Cr * self.K_SFr))

    def side_force_time_constants(self, V: float) -> tuple[float, float]:
        """s, (T_f, T_r) of the side-force lag at speed V [m/s], paper Eq. 5 (model.md §2)."""
        K_f, K_r = self.equivalent_cornering_stiffness()
        return K_f * self.K_PFf / V, K_r * self.K_PFr / V


@dataclass(frozen=True)
class DamperParams:
    """Semi-active dampers (paper Sec. 4.1, Fig. 15) and the passive design (Sec. 2.3)."""

    c_min: float = _param(100.0, "N.s/m", "lowest damping coefficient, Sec. 4.1", range=(0.0, 1e6))
    c_max: float = _param(10000.0, "N.s/m", "highest damping coefficient, Sec. 4.1", range=(0.0, 1e6))
    f_cut: float = _param(10.0, "Hz", "cut-off of the damper's first-order lag, Sec. 4.1",
                          range=(0.01, 1000.0))
    C_f: float = _param(2000.0, "N.s/m", "passive front damping (Sec. 2.3); the damping before the first command",
                        range=(0.0, 1e6))
    C_r: float = _param(1300.0, "N.s/m", "passive rear damping (Sec. 2.3); the damping before the first command",
                        range=(0.0, 1e6))

    @property
    def passive(self) -> tuple[float, float, float, float]:
        """N s/m, passive damping per wheel (1 FL, 2 FR, 3 RL, 4 RR)."""
        return (self.C_f, self.C_f, self.C_r, self.C_r)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs: vehicle, suspension, dampers, speed and model variant."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    suspension: SuspensionParams = field(default_factory=SuspensionParams)
    damper: DamperParams = field(default_factory=DamperParams)
    V: float = _param(DEFAULT_SPEED, "m/s", "forward speed (60 km/h), Sec. 3.4 and 4.1", range=(0.5, 100.0))
    use_suspension_model: bool = _param(
        True, "", "true: tire slip includes toe change (Table 2 A) and scuff (B) from suspension "
        "stroke, the paper's suspension model; false: the general model without them")
    tire_liftoff: bool = _param(
        False, "", "true: a tire that would be in tension leaves the road, without load or side force "
        "(model.md §13); false: the paper's linear tire, which also pulls")

    def with_values(self, **values) -> "PlantParams":
        """A copy with fields changed by their flat names, e.g. ``with_values(V=33.3, K_f=30e3)``."""
        groups = {"vehicle": {}, "suspension": {}, "damper": {}}
        top = {}
        for name, value in values.items():
            if name not in FLAT_FIELDS:
                raise KeyError(f"unknown plant parameter {name!r}; known: {', '.join(sorted(FLAT_FIELDS))}")
            group = FLAT_FIELDS[name][0]
            (top if group == "" else groups[group])[name] = value
        return replace(self, **top, **{g: replace(getattr(self, g), **v) for g, v in groups.items() if v})

    def flat(self) -> dict[str, float | bool]:
        """All parameters by their flat names."""
        out = {}
        for name, (group, _) in FLAT_FIELDS.items():
            out[name] = getattr(getattr(self, group) if group else self, name)
        return out


def _flat_fields() -> dict[str, tuple[str, object]]:
    """Flat parameter name -> (group attribute of PlantParams, '' at the top level; Field)."""
    out = {}
    for group, cls in (("vehicle", VehicleParams), ("suspension", SuspensionParams),
                       ("damper", DamperParams), ("", PlantParams)):
        for f in fields(cls):
            if "unit" in f.metadata:
                out[f.name] = (group, f)
    return out


#: Every plant parameter by its flat name (unique across the groups), with its field.
FLAT_FIELDS = _flat_fields()


def check_plant_params(p: PlantParams) -> list[str]:
    """Problems with a parameter set, each naming the parameter, its value and what is allowed.

    An empty list means the parameters are usable. Every parameter must lie in its
    plausible range (the field's ``range``: wide enough for any passenger or commercial
    vehicle, narrow enough that the discretisation stays finite -- docs/model.md §10),
    and the combinations must make sense. Used by the plant FMU at initialisation and
    by the harness before a run.
    """
    problems = []
    for name, value in p.flat().items():
        _, f = FLAT_FIELDS[name]
        if not isinstance(f.default, bool):
            problems.append(range_problem(name, value, *f.metadata["range"], f.metadata["unit"]))
    problems = [problem for problem in problems if problem]
    d = p.damper
    if d.c_min > d.c_max:
        problems.append(f"c_min = {d.c_min!r} > c_max = {d.c_max!r}: need c_min <= c_max")
    if p.suspension.compliance_sign not in (1.0, -1.0):
        problems.append(f"compliance_sign = {p.suspension.compliance_sign!r} is not allowed: +1 or -1")
    s = p.suspension
    for axle, K_C, K_SF in (("front", s.K_Cf, s.K_SFf), ("rear", s.K_Cr, s.K_SFr)):
        if 1.0 + s.compliance_sign * K_C * K_SF <= 0.0:
            problems.append(f"K_C{axle[0]} * K_SF{axle[0]} = {K_C * K_SF!r} makes the {axle} "
                            f"equivalent cornering stiffness of Eq. 4 non-positive")
    return problems

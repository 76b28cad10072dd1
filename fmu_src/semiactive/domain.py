"""The study's domain constants, one home for the FMUs, the synthesis and the harness.

Wheels are numbered 1 front-left, 2 front-right, 3 rear-left, 4 rear-right; every
per-wheel variable (``z_r1``, ``a_z1``, ``c_cmd1``, ...) follows that order.
"""
from . import designs

#: The four corners, in wheel-number order (1..4).
WHEELS = ("front-left", "front-right", "rear-left", "rear-right")
#: The designs HinfController runs from matrices shipped with it (fmu_src/designs/*.npz):
#: the paper's two H-infinity designs, with and without the suspension model, and their
#: balanced truncations (`semiactive.balanced_truncation`); read from the catalogue `semiactive.designs`.
MATRIX_DESIGNS = designs.names("matrix")
#: The designs that are a control law in the FMU's code, no matrices: semi-active
#: skyhook and mixed skyhook-ADD (`semiactive.simple_laws`).
LAW_DESIGNS = designs.names("law")
#: The folder of the controller FMU's resources that holds the matrix designs
#: (``resources/controllers/NAME.npz``).
CONTROLLER_RESOURCES = "controllers"
#: The controller designs: passive damping, then the others (docs/controller.md).
DESIGNS = designs.names()
#: Right track relative to the left (paper Sec. 3.2): equal, or opposite.
PHASES = ("coordinate", "antiphase")
#: m/s, the paper's forward speed (60 km/h, Sec. 3.4 and 4.1).
DEFAULT_SPEED = 16.7
#: s, the co-simulation exchange step (the paper's 1 ms), for which the plant and the
#: controller designs are discretised.
STEP = 1e-3
#: m, the distance over which the road rises from flat to its profile (docs/model.md §7).
FADE_IN = 10.0

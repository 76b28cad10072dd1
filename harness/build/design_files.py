"""The H-infinity designs the controller FMU carries: the shipped ones
(`harness.paths.DESIGNS_DIR`, fmu_src/designs/ of the checkout), or a synthesis's now,
and their update (``--update-designs``: python-control and slycot, the [synthesis] extra)."""
from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

from harness.paths import DESIGNS_DIR

#: The cache of synthesised controllers, relative to the current folder (build_fmu.py
#: gives its checkout's build/cache).
DEFAULT_CACHE = Path("build") / "cache"

log = logging.getLogger(__name__)


def controller_designs(dest: Path, cache: Path, synthesize: bool = False, designs: Path | None = None) -> Path:
    """The H-infinity designs the controller FMU carries, as ``dest/controllers/*.npz``:
    the shipped ones (``designs``, default `DESIGNS_DIR`), or with ``synthesize`` those of
    a synthesis now (through the cache ``cache``), the reduced ones reduced from it (needs
    the [synthesis] extra)."""
    from semiactive.domain import CONTROLLER_RESOURCES, MATRIX_DESIGNS
    designs = DESIGNS_DIR if designs is None else Path(designs)
    folder = dest / CONTROLLER_RESOURCES
    folder.mkdir()
    for design in MATRIX_DESIGNS:
        if synthesize:
            from semiactive import balanced_truncation  # build time only: needs control and slycot
            balanced_truncation.matrix_design(design, cache).save(folder / f"{design}.npz")
        else:
            shutil.copyfile(designs / f"{design}.npz", folder / f"{design}.npz")
        log.info("design %s ready", design)
    return folder


def update_designs(cache: Path = DEFAULT_CACHE, designs: Path | None = None) -> dict[str, str]:
    """Synthesise the H-infinity designs with this code, reduce those of
    `semiactive.balanced_truncation.REDUCED` (at their shipped orders), and ship them: ``designs``
    (default `DESIGNS_DIR`)/*.npz (a file that holds the same design,
    `semiactive.equivalence.same_design`, is kept as it is) and ``designs.json`` (each
    design's `semiactive.balanced_truncation.matrix_design_key`: the synthesis key of a full design;
    for a reduced one its full design's key, the reduction code and the order); returns
    the keys. Needs the [synthesis] extra."""
    from semiactive import balanced_truncation, equivalence
    from semiactive.controller import DiscreteController
    from semiactive.domain import MATRIX_DESIGNS

    designs = DESIGNS_DIR if designs is None else Path(designs)
    keys = {}
    for design in MATRIX_DESIGNS:
        fresh, path = balanced_truncation.matrix_design(design, cache), designs / f"{design}.npz"
        # No churn in git: the shipped file stays if it is the same design in another state
        # basis (another BLAS or processor flips states' signs; semiactive.equivalence).
        if not (path.is_file() and equivalence.same_design(DiscreteController.load(path), fresh)):
            fresh.save(path)
        keys[design] = balanced_truncation.matrix_design_key(design)
    (designs / "designs.json").write_text(json.dumps(keys, indent=1, sort_keys=True) + "\n")
    return keys

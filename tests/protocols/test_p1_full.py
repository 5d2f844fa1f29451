"""P1 on the small EW section to 50 % radial strain: the stress–strain and porosity curves,
monotone porosity, contact penetration within tolerance, kinetic energy small against internal.

The one full densification among the tests (about 35 000 increments on 7000 elements, with the
small CML elements mass-scaled to a 1e-4 s increment; 15–20 minutes on one core), in the ``long``
tier: ``make test-long``. Everything shorter is in test_protocols.py."""
from __future__ import annotations


import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.protocols import runner
from dolfdens.protocols.config import config_from_dict

from tests.paths import MESHES

MESH = MESHES / "ew_small"


@pytest.mark.long
def test_p1_small_ew_to_half_strain(tmp_path):
    config = config_from_dict({
        "tissue": {"mesh": str(MESH)},
        "material": {"moisture": "12%", "red": 1.0},
        "protocol": {"name": "P1", "strain": 0.5},
        "numerics": {"step_time": "3 s", "mass_damping": "5 1/s", "target_time_increment": "1e-4 s",
                     "outputs": 60},
        "output": {"field_frames": 6, "snapshot_strains": [0.1, 0.3, 0.5]}})
    result = runner.run(config, tmp_path / "p1", MPI.COMM_SELF)
    assert result.status == "finished", result.summary["reason"]
    history = result.history
    strain = np.array([r["strain"] for r in history])
    stress = np.array([r["stress_MPa"] for r in history])
    porosity = np.array([r["porosity"] for r in history])
    assert strain[-1] == pytest.approx(0.5, rel=1e-6)
    # the walls collapse: a stress peak, then a plateau below it, then densification
    assert stress.max() > 5.0 and porosity[-1] < 0.5 * porosity[0]
    # porosity falls monotonically while the plates close (an elastic spring-back of a neighbouring
    # lumen when a row snaps may re-open it by a trace: < 0.1 % of the porosity); once the plates stop
    # the compacted section relaxes a little (< 1 % of the porosity)
    closing = strain[1:] < 0.98 * strain[-1]
    assert np.all(np.diff(porosity)[closing] < 1e-3 * porosity[0])
    assert porosity[-1] < porosity.min() + 0.01 * porosity[0]
    # contact tolerance: no penetration beyond 2 % of the local wall thickness
    assert max(r["max_penetration_fraction"] for r in history) < 0.02
    # quasi-static: kinetic energy small against internal energy after the initial ramp (time average)
    assert result.summary["kinetic_to_internal_after_ramp"]["time_average"] < 0.05
    for name in ("stress_strain.png", "porosity.png", "energies.png", "snapshot_strain_50.0.png"):
        assert (result.out / name).is_file()

"""The reference triangle's rules (dolfdens.p2_element): the nodal rule of the inversion barrier is
exact for cubics and has every node among its points; a rule name that is not known is refused."""
from __future__ import annotations

from math import factorial

import numpy as np
import pytest

from dolfdens import p2_element
from dolfdens.errors import InputError
from dolfdens.model import materials


def test_the_nodal_rule_integrates_cubics_exactly_and_holds_the_six_nodes():
    """∫ x^a y^b over the reference triangle = a! b! / (a + b + 2)! (the Dirichlet integral): exact
    to round-off for a + b ≤ 3, not for the quartic x⁴ (the rule is of degree 3, as stated)."""
    points, weights = p2_element.quadrature(p2_element.NODAL_RULE)
    assert weights.sum() == pytest.approx(0.5, abs=1e-15)
    for node in p2_element.REFERENCE_NODES:
        assert np.any(np.all(np.isclose(points, node, atol=0), axis=1))
    for a in range(4):
        for b in range(4 - a):
            exact = factorial(a) * factorial(b) / factorial(a + b + 2)
            assert np.sum(weights * points[:, 0] ** a * points[:, 1] ** b) == pytest.approx(exact, rel=1e-14)
    assert np.sum(weights * points[:, 0] ** 4) != pytest.approx(factorial(4) / factorial(6), rel=1e-3)


def test_the_measure_metadata_names_the_rule_for_ffcx():
    metadata = p2_element.measure_metadata("nodal")
    assert metadata["quadrature_rule"] == "custom" and len(metadata["quadrature_weights"]) == 7
    assert p2_element.measure_metadata(4) == {"quadrature_degree": 4}


@pytest.mark.parametrize("rule", ["gauss", 0, 2.5])
def test_a_barrier_rule_that_is_not_known_is_refused(rule):
    with pytest.raises(InputError, match="barrier_rule"):
        materials.MaterialModel("hencky", barrier_rule=rule)

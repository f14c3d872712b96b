"""The two-direction split that says whether a policy's seeded chunks choose between modes at one state."""

from __future__ import annotations

import numpy as np
import pytest

from vla_lie_head.experiment.chunk_modes import two_direction_split


def test_two_modes_are_found_with_their_weights():
    rng = np.random.default_rng(0)
    angles = np.concatenate([-105 + 3 * rng.standard_normal(24), 135 + 3 * rng.standard_normal(8)])
    split = two_direction_split(rng.permutation(angles))
    centres = sorted([split["centre_a_deg"], split["centre_b_deg"]])
    assert centres[0] == pytest.approx(-105, abs=2) and centres[1] == pytest.approx(135, abs=2)
    assert split["minority_share"] == pytest.approx(0.25)
    assert split["separation_deg"] == pytest.approx(120, abs=3)


def test_one_direction_has_no_minority_even_across_the_plus_minus_180_cut():
    assert two_direction_split(np.full(32, 138.0))["minority_share"] == 0.0
    split = two_direction_split(np.array([179.0, -179.0, 178.0, -178.0]))  # one mode straddling the cut
    assert split["separation_deg"] < 5 and split["minority_share"] == 0.0

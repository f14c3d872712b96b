"""The harness's seam: every policy kind declares the gripper convention of its chunks, and a run in the
other convention is refused before any episode (it would silently invert the gripper)."""

from __future__ import annotations

import pytest

from libero_eval.oft_policy import OFTPolicy
from libero_eval.policies import BASELINES, check_gripper_convention
from libero_eval.scripted import ScriptedPolicy
from vla_lie_head.policy import VLAPolicy


def test_every_policy_kind_declares_its_convention():
    assert {name: cls().gripper_convention for name, cls in BASELINES.items()} == {"random": "libero", "zero": "libero"}
    assert ScriptedPolicy().gripper_convention == "libero"
    assert VLAPolicy.make_processor is not OFTPolicy.make_processor  # OFT's checkpoints plug in their own processor


def test_a_run_in_the_other_convention_is_refused():
    check_gripper_convention(ScriptedPolicy(), "libero", "scripted")
    check_gripper_convention(object(), "oft", "remote")  # a policy that declares nothing is not checked
    with pytest.raises(ValueError, match=r"policy zero: outputs the gripper in the 'libero' convention, but this run "
                                         r"uses 'oft' \(--gripper-convention libero\)"):
        check_gripper_convention(BASELINES["zero"](), "oft", "zero")

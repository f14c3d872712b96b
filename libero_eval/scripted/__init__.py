"""A scripted expert for a few LIBERO tasks: privileged state in, OSC_POSE actions out.

It is the harness's reference check: it succeeds only if success detection, the action convention
(world-frame delta position 0.05 m/unit, left-multiplied delta rotation 0.5 rad/unit, gripper -1
open / +1 close) and the episode accounting are all right.
"""

from .choices import Choices, canonical, draw
from .plans import PLANS, plan_for
from .policy import ScriptedPolicy

__all__ = ["PLANS", "Choices", "ScriptedPolicy", "canonical", "draw", "plan_for"]

"""Write demonstration files in LIBERO's schema, in one of three layouts (synthetic data, regeneration, tests).

``released``: the attributes LIBERO's ``create_dataset.py`` writes (``env_name``, ``problem_info``,
``macros_image_convention``, ``bddl_file_name``, ``bddl_file_content``, ``env_args``, ``num_demos``,
``total`` on ``data``; ``num_samples``, ``model_file``, ``init_state`` on each demo).
``regenerated``: what OFT's regenerator writes: the same datasets and no attributes (extra attributes,
e.g. ground truth, are allowed on demo groups and ignored by LIBERO readers).
``raw``: a demo before its images are rendered, as LIBERO's collection step leaves it for ``create_dataset.py``
(``states``, ``actions``, ``model_file``), here with the released attributes and every non-image dataset; the
regenerator (``vla_lie_head.data.regenerate``) replays it and renders the cameras (the scripted recorder).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np

EXPERT_ACTIONS_KEY = "expert_actions"  # DemoArrays.expert_actions' dataset, beside ``actions``
LAYOUTS = ("released", "regenerated")  # what the data readers train on
WRITE_LAYOUTS = (*LAYOUTS, "raw")  # ... and the raw layout, which only the regenerator reads


@dataclass
class DemoArrays:
    """One demo as LIBERO stores it (images as rendered, i.e. upside down)."""

    actions: np.ndarray          # (T, 7)
    agentview_rgb: np.ndarray | None    # (T, H, W, 3) uint8; None in the raw layout (not rendered)
    eye_in_hand_rgb: np.ndarray | None  # (T, H, W, 3) uint8; None in the raw layout
    ee_states: np.ndarray        # (T, 6) pos + axis-angle
    gripper_states: np.ndarray   # (T, 2)
    joint_states: np.ndarray     # (T, 7)
    states: np.ndarray           # (T, S) flattened simulator states
    robot_states: np.ndarray     # (T, 9) gripper qpos (2) + eef pos (3) + eef quat xyzw (4)
    attrs: dict[str, Any] = field(default_factory=dict)   # extra demo attributes
    model_file: str = ""         # released layout: the MuJoCo XML of the episode
    # (T, 7) the expert's clean action at each state when ``actions`` were executed with noise (DART,
    # libero_eval/scripted/execution_noise.py); an extra dataset LIBERO's readers ignore. None: not written.
    expert_actions: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def check_layout(layout: str, allowed: tuple[str, ...] = LAYOUTS) -> str:
    if layout not in allowed:
        raise ValueError(f"unknown layout {layout!r}; expected one of {list(allowed)}")
    return layout


def write_demo(data: h5py.Group, key: str, demo: DemoArrays, layout: str,
               compression: str | None = None, images: bool = True) -> h5py.Group:
    """Create ``data/<key>`` with the LIBERO datasets (images chunked per frame; none in the raw layout).

    ``images=False``: a regenerated demo without camera frames (``RegenerateConfig.cameras``), for a
    policy that reads none (the privileged-state condition); readers that need frames refuse it by name.
    """
    check_layout(layout, WRITE_LAYOUTS)
    if not images and layout != "regenerated":
        raise ValueError(f"write_demo({key!r}): images=False is for the regenerated layout only, not {layout!r}")
    images = images and layout != "raw"
    if images:
        for name in ("agentview_rgb", "eye_in_hand_rgb"):
            if getattr(demo, name) is None:
                raise ValueError(f"write_demo({key!r}): DemoArrays.{name} is None; the {layout} layout stores images")
    T = len(demo)
    grp = data.create_group(key)
    obs = grp.create_group("obs")
    ee = np.asarray(demo.ee_states, dtype=np.float64)
    obs.create_dataset("gripper_states", data=np.asarray(demo.gripper_states, dtype=np.float64))
    obs.create_dataset("joint_states", data=np.asarray(demo.joint_states, dtype=np.float64))
    obs.create_dataset("ee_states", data=ee)
    obs.create_dataset("ee_pos", data=ee[:, :3])
    obs.create_dataset("ee_ori", data=ee[:, 3:])
    if images:
        for name in ("agentview_rgb", "eye_in_hand_rgb"):
            img = np.asarray(getattr(demo, name), dtype=np.uint8)
            img_kw: dict[str, Any] = {"compression": compression, "chunks": (1, *img.shape[1:])} if compression else {}
            obs.create_dataset(name, data=img, **img_kw)
    grp.create_dataset("actions", data=np.asarray(demo.actions, dtype=np.float64))
    if demo.expert_actions is not None:
        if np.shape(demo.expert_actions) != np.shape(demo.actions):
            raise ValueError(f"write_demo({key!r}): expert_actions has shape {np.shape(demo.expert_actions)}, "
                             f"expected the actions' {np.shape(demo.actions)}")
        grp.create_dataset(EXPERT_ACTIONS_KEY, data=np.asarray(demo.expert_actions, dtype=np.float64))
    grp.create_dataset("states", data=np.asarray(demo.states, dtype=np.float64))
    grp.create_dataset("robot_states", data=np.asarray(demo.robot_states, dtype=np.float64))
    last = np.zeros(T, dtype=np.uint8)
    last[-1] = 1
    grp.create_dataset("rewards", data=last)
    grp.create_dataset("dones", data=last.copy())
    if layout in ("released", "raw"):
        grp.attrs["num_samples"] = T
        grp.attrs["model_file"] = demo.model_file
        grp.attrs["init_state"] = np.asarray(demo.states[0], dtype=np.float64)
    for k, v in demo.attrs.items():
        grp.attrs[k] = v
    return grp


def write_released_attrs(data: h5py.Group, *, env_name: str, problem_name: str, instruction: str,
                         bddl_file_name: str, bddl_file_content: str, env_kwargs: dict[str, Any],
                         num_demos: int, total: int, domain_name: str = "libero") -> None:
    """The ``data`` attributes of LIBERO's released files."""
    data.attrs["env_name"] = env_name
    data.attrs["problem_info"] = json.dumps({"problem_name": problem_name, "domain_name": domain_name,
                                             "language_instruction": instruction})
    data.attrs["macros_image_convention"] = "opengl"
    data.attrs["bddl_file_name"] = bddl_file_name
    data.attrs["bddl_file_content"] = bddl_file_content
    data.attrs["env_args"] = json.dumps({"type": 1, "env_name": env_name, "problem_name": problem_name,
                                         "bddl_file": bddl_file_name, "env_kwargs": env_kwargs})
    data.attrs["num_demos"] = int(num_demos)
    data.attrs["total"] = int(total)

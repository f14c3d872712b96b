"""``keypose``: absolute end-effector keyposes in the world frame, across the axis-angle cut at pi.

An object lies with its frame ``T_obj = (R_obj, p_obj)``, ``R_obj = Rx(pi) exp(delta)`` with
``|delta| <= 0.3`` rad: the gripper-down pose (a half turn about x) tilted by up to 0.3 rad, so every
keypose rotation has an angle near pi, where axis-angle coordinates wrap. The object can be grasped in
K in {2, 3, 4} ways (its symmetry): grasp k is ``T_obj S_k``, ``S_k`` a rotation by ``2 pi k / K`` about
the object's vertical axis through the point ``c`` (object frame, 1.5-3 cm off the origin), i.e. a screw
that couples the large rotation with a translation of up to 2 |c|. The true keypose is grasp k with
probability ``w_k`` plus small right-perturbed rotation and translation jitter. The observation holds
``R_obj`` (9), ``p_obj``, ``c`` (x, y), K one-hot and the weights (padded to 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .poses import categorical, poses_to_actions, rotvec_to_matrix, uniform_ball
from .task_base import ModeCenters, Scenes, StudyTask

MAX_MODES = 4


@dataclass
class KeyposeTaskConfig:
    tilt: float = 0.3                 # rad, radius of the orientation ball around gripper-down
    num_modes: tuple[int, ...] = (2, 3, 4)
    position_box: tuple[float, float, float] = (0.3, 0.3, 0.2)  # units (1 unit = 10 cm), half widths
    offset_range: tuple[float, float] = (0.15, 0.3)             # |c| in units
    min_weight: float = 0.1
    jitter_rot: float = 0.05          # rad, per axis, right perturbation
    jitter_trans: float = 0.03        # units, per axis
    hit_tolerance: float = 0.25


def _rot_z(phi: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    out = np.zeros(phi.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


class KeyposeTask(StudyTask):
    name = "keypose"
    target = "pose"
    rot_scale = float(np.pi)
    unit_m = 0.1
    chunk_size = 1
    obs_dim = 9 + 3 + 2 + 3 + MAX_MODES
    grip = 1.0

    def __init__(self, cfg: KeyposeTaskConfig | None = None) -> None:
        self.cfg = cfg or KeyposeTaskConfig()
        self.hit_tolerance = self.cfg.hit_tolerance

    def _weights(self, rng: np.random.Generator, k: np.ndarray) -> np.ndarray:
        """Dirichlet(2) weights over the first k modes, each >= min_weight (redrawn until so)."""
        n = k.shape[0]
        w = np.zeros((n, MAX_MODES))
        todo = np.arange(n)
        while todo.size:
            g = rng.gamma(2.0, size=(todo.size, MAX_MODES)) * (np.arange(MAX_MODES) < k[todo, None])
            w[todo] = g / g.sum(-1, keepdims=True)
            ok = ((w[todo] >= self.cfg.min_weight) | (np.arange(MAX_MODES) >= k[todo, None])).all(-1)
            todo = todo[~ok]
        return w

    def draw_scenes(self, n: int, rng: np.random.Generator) -> Scenes:
        c = self.cfg
        r_obj = rotvec_to_matrix(np.array([np.pi, 0.0, 0.0])) @ rotvec_to_matrix(uniform_ball(rng, n, c.tilt))
        p_obj = rng.uniform(-1, 1, (n, 3)) * np.asarray(c.position_box)
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = rng.uniform(*c.offset_range, n)
        off = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros(n)], -1)
        k = rng.choice(np.asarray(c.num_modes), n)
        w = self._weights(rng, k)
        onehot = (k[:, None] == np.arange(2, 2 + 3)).astype(np.float64)
        obs = np.concatenate([r_obj.reshape(n, 9), p_obj, off[:, :2], onehot, w], -1).astype(np.float32)
        return Scenes(obs, {"r_obj": r_obj, "p_obj": p_obj, "offset": off, "k": k, "weights": w})

    def _grasps(self, scenes: Scenes) -> tuple[np.ndarray, np.ndarray]:
        """Mode poses ``(N, 4, 3, 3)``, ``(N, 4, 3)`` (modes >= K are placeholders)."""
        P = scenes.params
        phi = 2 * np.pi * np.arange(MAX_MODES)[None] / P["k"][:, None]          # (N, 4)
        rz = _rot_z(phi)
        rot = P["r_obj"][:, None] @ rz
        c = P["offset"][:, None, :, None]                                          # (N, 1, 3, 1)
        trans = P["p_obj"][:, None] + (P["r_obj"][:, None] @ (c - rz @ c))[..., 0]
        return rot, trans

    def sample_truth(self, scenes: Scenes, m: int, rng: np.random.Generator) -> np.ndarray:
        return self.truth_from_draws(scenes, self.truth_draws(scenes, m, rng))

    def truth_draws(self, scenes: Scenes, m: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The random part of :meth:`sample_truth` (grasp, jitter), in its order: split off so the
        deterministic part can run once on several generators' draws (the study's seed ensembles)."""
        n = len(scenes)
        k = categorical(rng, scenes.params["weights"], m)
        return {"k": k, "rot": rng.normal(size=(n, m, 3)), "trans": rng.normal(size=(n, m, 3))}

    def truth_from_draws(self, scenes: Scenes, draws: dict[str, np.ndarray]) -> np.ndarray:
        """True keyposes ``(N, m, 1, 7)`` from :meth:`truth_draws` (row by row: scenes may be concatenated)."""
        c, k = self.cfg, draws["k"]
        rot, trans = self._grasps(scenes)
        R = np.take_along_axis(rot, k[..., None, None], 1)                       # (N, m, 3, 3)
        p = np.take_along_axis(trans, k[..., None], 1)
        R = R @ rotvec_to_matrix(draws["rot"] * c.jitter_rot)
        p = p + draws["trans"] * c.jitter_trans
        return poses_to_actions(R, p, self.rot_scale, self.grip)[:, :, None]      # (N, m, 1, 7)

    def mode_centers(self, scenes: Scenes) -> ModeCenters:
        rot, trans = self._grasps(scenes)
        centers = poses_to_actions(rot, trans, self.rot_scale, self.grip)[:, :, None]
        mode = np.where(np.arange(MAX_MODES)[None] < scenes.params["k"][:, None], np.arange(MAX_MODES)[None], -1)
        return ModeCenters(centers, mode, scenes.params["weights"])

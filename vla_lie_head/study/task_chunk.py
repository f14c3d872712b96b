"""``chunk``: 8 poses relative to the current pose along a screw whose total rotation can pass pi.

The end effector at ``(R, p)`` (world frame) must reach a goal ``(R_g, p_g)`` whose relative rotation
``R_g R^T = exp(theta u)`` is reached either the short way (``w = theta u``) or the long way
(``w = -(2 pi - theta) u``, more than a half turn): two modes, weights ``(w_s, 1 - w_s)``. Each mode is
the world-frame screw ``T(s) = exp(s (w, v)) T_0`` that ends at the goal (``v = V(w)^-1 (p_g - R_G p)``),
sampled at ``s_h = (h / 8)^gamma`` with a random speed profile ``gamma`` (log-uniform), so every true
chunk ends exactly at the goal. Chunk step h is OSC_POSE's world-frame target relative to the chunk's
start pose: ``goal_ori = dR_h @ R``, ``goal_pos = p + dp_h``. The observation: ``R_g R^T`` (9), ``p``,
``p_g - p`` and ``w_s``, all computable from the robot's current state, so the same task drives the
closed-loop integrator (:mod:`vla_lie_head.study.integrator`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .poses import (categorical, left_jacobian, matrix_to_rotvec, poses_to_actions, random_unit_vectors,
                    rotvec_to_matrix, uniform_ball)
from .task_base import ModeCenters, Scenes, StudyTask


@dataclass
class ChunkTaskConfig:
    chunk_size: int = 8
    tilt: float = 0.3                          # start orientation: gripper-down within this radius (rad)
    position_box: float = 0.3                  # start position half width (units; 1 unit = 10 cm)
    goal_radius: float = 0.4                   # |p_g - p| (units)
    angle_range: tuple[float, float] = (0.3, 2.9)  # theta of the short way (rad)
    weight_range: tuple[float, float] = (0.25, 0.75)
    gamma_range: tuple[float, float] = (0.7, 1.4)
    max_translation: float = 0.95              # every |dp_i| along both screws stays below (units)
    centers_per_mode: int = 9
    hit_tolerance: float = 0.15


class ChunkTask(StudyTask):
    name = "chunk"
    target = "pose"
    rot_scale = float(np.pi)
    unit_m = 0.1
    obs_dim = 16
    grip = -1.0

    def __init__(self, cfg: ChunkTaskConfig | None = None) -> None:
        self.cfg = cfg or ChunkTaskConfig()
        self.chunk_size = self.cfg.chunk_size
        self.hit_tolerance = self.cfg.hit_tolerance

    # ------------------------------------------------------------------ scenes
    def scenes_from_states(self, R: np.ndarray, p: np.ndarray, R_goal: np.ndarray, p_goal: np.ndarray,
                           w_short: np.ndarray) -> Scenes:
        """Observation and screw modes from the current poses (N, 3, 3), (N, 3) and the goals."""
        G = R_goal @ np.swapaxes(R, -1, -2)
        w_s = matrix_to_rotvec(G)                                               # (N, 3), angle <= pi
        theta = np.linalg.norm(w_s, axis=-1, keepdims=True)
        u = w_s / np.maximum(theta, 1e-12)
        w_l = -(2 * np.pi - theta) * u
        t_g = p_goal - (G @ p[..., None])[..., 0]
        modes = []
        for w in (w_s, w_l):
            v = np.linalg.solve(left_jacobian(w), t_g[..., None])[..., 0]
            modes.append(np.concatenate([w, v], -1))
        obs = np.concatenate([G.reshape(-1, 9), p, p_goal - p, w_short[:, None]], -1).astype(np.float32)
        weights = np.stack([w_short, 1 - w_short], -1)
        return Scenes(obs, {"screws": np.stack(modes, 1), "p": p, "R": R, "R_goal": R_goal,
                            "p_goal": p_goal, "weights": weights})

    def _max_translation(self, scenes: Scenes, block: int = 1024) -> np.ndarray:
        """The largest |dp| component along each scene's two screws (33 points), in blocks of scenes: large
        temporaries cost more in fresh memory pages than in arithmetic here."""
        s = np.linspace(0, 1, 33)[None, None]
        screws, p = scenes.params["screws"], scenes.params["p"]
        out = np.empty(len(scenes))
        for i in range(0, len(scenes), block):
            _, dp = self._path(screws[i:i + block, :, None], p[i:i + block, None, None], s)
            out[i:i + block] = np.abs(dp).max(axis=(1, 2, 3))
        return out

    def draw_scenes(self, n: int, rng: np.random.Generator) -> Scenes:
        c = self.cfg
        parts = []
        need = n
        while need > 0:
            m = 2 * need + 8
            R = rotvec_to_matrix(np.array([np.pi, 0, 0])) @ rotvec_to_matrix(uniform_ball(rng, m, c.tilt))
            p = rng.uniform(-c.position_box, c.position_box, (m, 3))
            theta = rng.uniform(*c.angle_range, (m, 1))
            R_goal = rotvec_to_matrix(theta * random_unit_vectors(rng, m)) @ R
            p_goal = p + uniform_ball(rng, m, c.goal_radius)
            sc = self.scenes_from_states(R, p, R_goal, p_goal, rng.uniform(*c.weight_range, m))
            ok = np.flatnonzero(self._max_translation(sc) <= c.max_translation)[:need]
            parts.append(sc.subset(ok))
            need -= ok.size
        return Scenes(np.concatenate([s.obs for s in parts]),
                      {k: np.concatenate([s.params[k] for s in parts]) for k in parts[0].params})

    # ------------------------------------------------------------------ the screws
    @staticmethod
    def _path(screw: np.ndarray, p0: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``dR, dp`` at progress ``s`` of the world-frame screw ``(w, v)`` from position ``p0``.

        ``screw (..., 6)``, ``p0 (..., 3)`` and ``s (...)`` broadcast; ``T(s) = exp(s (w, v)) T_0``, so
        ``dR = exp(s w)`` and ``dp = exp(s w) p0 + V(s w) s v - p0``.
        """
        sw = s[..., None] * screw[..., :3]
        dR = rotvec_to_matrix(sw)
        sv = s[..., None] * screw[..., 3:6]
        p0 = np.broadcast_to(p0, sw.shape)
        dp = (dR @ p0[..., None])[..., 0] + (left_jacobian(sw) @ sv[..., None])[..., 0] - p0
        return dR, dp

    def _chunks(self, screws: np.ndarray, p0: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        """Actions ``(N, M, H, 7)`` for screws ``(N, M, 6)`` and profiles ``gamma (N, M)``."""
        h = np.arange(1, self.chunk_size + 1) / self.chunk_size
        s = h[None, None] ** gamma[..., None]                                     # (N, M, H)
        dR, dp = self._path(screws[:, :, None], p0[:, None, None], s)
        return poses_to_actions(dR, dp, self.rot_scale, self.grip)

    def sample_truth(self, scenes: Scenes, m: int, rng: np.random.Generator) -> np.ndarray:
        return self.truth_from_draws(scenes, self.truth_draws(scenes, m, rng))

    def truth_draws(self, scenes: Scenes, m: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The random part of :meth:`sample_truth` (mode, speed profile), in its order: split off so the
        deterministic part can run once on several generators' draws (the study's seed ensembles)."""
        k = categorical(rng, scenes.params["weights"], m)
        lo, hi = np.log(self.cfg.gamma_range)
        return {"k": k, "gamma": np.exp(rng.uniform(lo, hi, k.shape))}

    def truth_from_draws(self, scenes: Scenes, draws: dict[str, np.ndarray]) -> np.ndarray:
        """True chunks ``(N, m, H, 7)`` from :meth:`truth_draws` (row by row: scenes may be concatenated)."""
        screws = np.take_along_axis(scenes.params["screws"], draws["k"][..., None], 1)
        return self._chunks(screws, scenes.params["p"], draws["gamma"])

    def mode_centers(self, scenes: Scenes) -> ModeCenters:
        g = np.exp(np.linspace(*np.log(self.cfg.gamma_range), self.cfg.centers_per_mode))
        n, c = len(scenes), self.cfg.centers_per_mode
        screws = np.repeat(scenes.params["screws"], c, 1)                         # (N, 2C, 6)
        gamma = np.broadcast_to(np.tile(g, 2), (n, 2 * c))
        mode = np.broadcast_to(np.repeat(np.arange(2), c), (n, 2 * c)).copy()
        return ModeCenters(self._chunks(screws, scenes.params["p"], gamma), mode, scenes.params["weights"])

"""The score-matching heads (``euclidean``, ``lie``, ``so3xr3``, ``rotmat9``, ``rot6d``): one class,
parameterized by a geometry (``vla_lie_head.geometry``) and a target (``heads/targets.py``).

Coordinates: ``x_0 = target_to_state(geometry, a, target)`` -- for the LIBERO ``delta`` target and the
twist geometries exactly the twist ``(0.5 a[3:6], a[0:3])`` as before; ``geometry.state_dim`` (6, 12 or
9) numbers per chunk step, which is the denoiser's input and output width. The group maths (noising,
clean estimate, sampling) use these coordinates as they are. Only the *network input* is
standardized: ``x_in = (x_t - a_t mu) / sqrt(a_t^2 std^2 + (s_t n)^2)`` per state dim, with mu/std the
state statistics (``targets.py``: exact from the action statistics for twist states of deltas, a
Monte-Carlo push-forward otherwise, or the caller's exact ``state_stats``; for the group geometries the
variance formula is the flat approximation, which is all an input scaling needs) and ``n = 1`` or, with
``sigma_in_data_std``, ``n = std`` (noise measured per dim in data stds, ``scaled_noise.py``). The noise
level enters as ``c_noise = log(s_t) / 4`` through a Fourier embedding. The head outputs the predicted
noise z_hat; with ``precondition`` (default) it is ``z_hat = s n (x_t - a mu) / var + (a std / sqrt(var)) N``
with ``var = a^2 std^2 + (s n)^2``: the posterior mean of z under a Gaussian prior on x_0 plus a
unit-scale network residual N (EDM's c_skip / c_out, written for noise prediction; N's last layer starts
at zero). Below s ~ 0.05 the noise is essentially unpredictable from a chunk (an inherent floor of
eps-prediction: its loss stays ~1 there), which costs little: those levels move x0_hat by ~s.

Loss (the paper's eq. "loss": ``lambda_s L_score + lambda_p L_pos + lambda_g L_grip``), with
``t ~ U(0, 1)`` per chunk and ``z ~ N(0, I_D)`` per step:

* ``L_score = mean_{b,h,i} w (z_hat - z)^2`` (the paper sums over steps; the mean keeps the scale
  independent of H, and the lambdas absorb constants); ``w = 1`` by default; with
  ``loss_weighting: edm``, EDM's ``lambda(sigma) = (sigma^2 + sigma_data^2) / (sigma sigma_data)^2`` on the
  clean-estimate error, which for noise prediction is ``w = var / (a std)^2 = 1 + (s n / (a std))^2`` per
  dim: exactly an unweighted MSE on the network's residual N (EDM's unit-variance training target). Our
  ``t`` is log-uniform in ``s``, not EDM's log-normal, so high levels weigh more than in EDM.
  ``score_entry_weights: dof`` weighs the rotation block and the translation block by their degrees of
  freedom (3 each) instead of by how many numbers store them: a flat rotation matrix (9) or 6-D frame (6)
  otherwise takes 75% / 67% of the mean, where every twist state gives rotation 50%. Each rotation entry
  gets ``3 / (state_dim - 3)``, the loss is ``sum_i w_i err_i / sum_i w_i``: for the 6-D states exactly the
  mean.
* ``L_pos``: our choice, since the paper only says "mean squared error on translation components".
  We take the clean estimate ``x0_hat = geometry.clean_estimate(x_t, z_hat, s_t)`` (exactly the one
  the sampler uses) and penalize ``mean (v(x0_hat) - a_t v(x_0))^2`` over the 3 translation
  coordinates ``v = x[..., geometry.translation]``. Why these coordinates: for deltas ``v`` *is* the
  commanded translation ``a[0:3]`` that the controller executes, so ``L_pos`` is the MSE of the executed
  position delta, in the same units for every geometry, and the geometry enters only through the
  clean estimate (for the Lie head it couples rotation and translation errors through
  ``log(exp(x_t) exp(-s z_hat))``). For the VE schedule ``a_t = 1``, i.e. exactly ``clean_estimate(...)``
  against ``x_0``; for VP we compare to ``a_t x_0`` instead of dividing by ``a_t``, which would amplify
  errors by up to 10x at the noisiest levels.
  ``pos_loss_coordinates: executed`` (the geometry study's setting) compares instead the position the
  controller executes (``targets.executed_translation``): for pose targets the translation of the pose,
  which for ``lie`` is that of ``exp(x0_hat)`` rather than its coordinate ``v = J_l(omega)^-1 p`` (0.48 units
  from p on average on the study's keypose task, and discontinuous at the axis-angle cut); for deltas it is
  the same coordinates as above. So every geometry pays ``L_pos`` on one quantity.
* ``L_grip``: BCE of a separate sigmoid classifier against ``a[6] > 0``.
* the paper gives no values for the lambdas; defaults ``lambda_s = lambda_p = lambda_g = 1`` (all three
  terms are O(1) at initialisation).

Prediction: the sampler (``samplers.py``: deterministic DDIM by default, or the ancestral ``stochastic``
one; K = 10 steps; the ``standard`` prior by default or the ``data`` prior from the state statistics)
runs on features projected once; the final sample is the last clean estimate (for ``lie`` the log of a
group element, no projection; for ``rotmat9`` / ``rot6d`` the SVD / Gram-Schmidt projection of
``state_to_target``). Bounds: for ``delta`` the final pose dims are clipped to [-1, 1] -- the only place
anything is clipped; for a trained network this is a no-op except for outliers (for the Lie head
clipping a twist component changes the group element, so it is kept out of the sampling loop); a
``pose`` target is not clipped. The gripper is ``2 p - 1`` in [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.geometry import GEOMETRIES, ActionGeometry, build_geometry
from vla_lie_head.heads.base import ACTION_DIM, ActionHead, Generators
from vla_lie_head.heads.gripper import GripperClassifier, gripper_accuracy, gripper_bce, gripper_to_libero
from vla_lie_head.heads.layers import CONDITIONINGS, ChunkDenoiser
from vla_lie_head.heads.samplers import SAMPLERS
from vla_lie_head.heads.scaled_noise import ScaledNoiseGeometry
from vla_lie_head.heads.schedules import SCHEDULES, build_schedule, forward_noise
from vla_lie_head.heads.targets import (TARGETS, StateStatistics, default_state_statistics, default_target_states,
                                       denoiser_embedding, embedding_statistics, executed_translation, state_to_target,
                                       target_to_state)
from vla_lie_head.normalization import DimensionStatistics

PRIORS = ("standard", "data", "marginal")
LOSS_WEIGHTINGS = ("none", "edm")
SCORE_ENTRY_WEIGHTS = ("uniform", "dof")
DENOISER_INPUTS = ("state", "embedding", "executed_embedding", "pose_embedding")
SKIPS = ("flat", "tangent")
POS_LOSS_COORDINATES = ("state", "executed")


@dataclass
class ScoreHeadConfig:
    name: str = "lie"  # a registered score head: "euclidean" | "lie" | "so3xr3" | "rotmat9" | "rot6d"
    geometry: str | None = None  # None: the head's name (the geometry is the only difference between heads)
    target: str = "delta"  # "delta" (LIBERO actions) | "pose" (a = (p, rotvec(R) / rot_scale, grip))
    rot_scale: float = 0.5  # radians per rotation action unit (robosuite OSC_POSE)
    chunk_size: int = DEFAULT_SHAPES.chunk_size  # a policy sets it to its own (PolicyConfig)
    width: int = 256
    num_layers: int = 3
    num_attention_heads: int = 4
    mlp_ratio: float = 4.0
    # how features and noise level reach the denoiser's blocks: "add" (summed into the tokens) | "adaln"
    # (they also scale, shift and gate every block: layers.AdaLNBlock)
    conditioning: str = "add"
    noise_embedding_dim: int = 64
    gripper_hidden_dim: int = 256
    schedule: str = "ve"  # "ve" (paper) | "vp"
    sigma_min: float | None = None  # None: the schedule's default (0.002)
    sigma_max: float | None = None  # None: the schedule's default (ve 1.0, vp 0.995)
    sampler: str = "deterministic"  # "deterministic" (DDIM eta 0) | "stochastic" (ancestral, eta 1)
    prior: str = "standard"  # "standard": perturb(0, eps, s_1) | "data": Gaussian from the state statistics
    #                          | "marginal": perturb(x0, eps, s_1), x0 from a bank of training states (exact)
    prior_bank_size: int = 1024  # training states the "marginal" prior keeps (a buffer of the head)
    # "state": the standardized noisy state (principal-log coordinates for lie / so3xr3, which jump at the
    # axis-angle cut) | "embedding": geometry.embed, continuous and one-to-one for every geometry |
    # "executed_embedding": the same with the executed translation (targets.denoiser_embedding; differs from
    # "embedding" only for lie on delta targets, where exp(x)'s translation J_l(omega) v is not the commanded a[0:3])
    # | "pose_embedding": [vec R, executed translation] of the valid pose nearest the state, for every geometry (a
    # flat rotation state's off-manifold entries do not reach the network; for lie / so3xr3 = executed_embedding)
    denoiser_input: str = "state"
    # L_pos compares "state": the state's translation coordinates (for lie on poses J_l^-1 p) | "executed":
    # the position the controller executes (targets.executed_translation), the same quantity for every geometry
    pos_loss_coordinates: str = "state"
    num_inference_steps: int = 10
    lambda_score: float = 1.0
    lambda_pos: float = 1.0
    lambda_gripper: float = 1.0
    precondition: bool = True  # EDM-style skip: z_hat = linear estimate + c_out * network (see denoise)
    # the skip's coordinates: "flat": the state minus the state mean | "tangent": the geometry's own tangent
    # coordinates at the data's group mean (geometry.relative / geometry.mean); the same for the flat geometries
    skip: str = "flat"
    loss_weighting: str = "none"  # "none" | "edm" (unit weight on the network residual, see the docstring)
    # L_score's weight per state entry: "uniform" (the mean) | "dof" (rotation and translation by their 3 DOF each)
    score_entry_weights: str = "uniform"
    sigma_in_data_std: bool = False  # noise level per state dim in units of the data's std

    def __post_init__(self) -> None:
        if self.name not in GEOMETRIES:
            raise ValueError(f"ScoreHeadConfig.name must be one of {sorted(GEOMETRIES)}, got {self.name!r}")
        if self.geometry is None:
            self.geometry = self.name
        choices = {"geometry": sorted(GEOMETRIES), "target": TARGETS, "prior": PRIORS,
                   "loss_weighting": LOSS_WEIGHTINGS, "score_entry_weights": SCORE_ENTRY_WEIGHTS,
                   "denoiser_input": DENOISER_INPUTS,
                   "pos_loss_coordinates": POS_LOSS_COORDINATES, "skip": SKIPS, "conditioning": CONDITIONINGS}
        for key, valid in choices.items():
            if getattr(self, key) not in valid:
                raise ValueError(f"ScoreHeadConfig.{key}: unknown {getattr(self, key)!r}; expected one of {list(valid)}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"ScoreHeadConfig.schedule: unknown {self.schedule!r}; expected one of {sorted(SCHEDULES)}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"ScoreHeadConfig.sampler: unknown {self.sampler!r}; expected one of {sorted(SAMPLERS)}")
        for key in ("chunk_size", "width", "num_layers", "num_attention_heads", "noise_embedding_dim",
                    "gripper_hidden_dim", "num_inference_steps", "prior_bank_size"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ScoreHeadConfig.{key} must be a positive int, got {value!r}")
        if self.width % self.num_attention_heads:
            raise ValueError(
                f"ScoreHeadConfig.width ({self.width}) must be divisible by num_attention_heads "
                f"({self.num_attention_heads})"
            )
        if self.noise_embedding_dim % 2:
            raise ValueError(f"ScoreHeadConfig.noise_embedding_dim must be even, got {self.noise_embedding_dim}")
        for key in ("lambda_score", "lambda_pos", "lambda_gripper"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"ScoreHeadConfig.{key} must be >= 0, got {getattr(self, key)!r}")
        build_schedule(self.schedule, self.sigma_min, self.sigma_max)  # validates the sigma range
        if self.denoiser_input != "state" and self.precondition and self.skip == "flat":
            raise ValueError("ScoreHeadConfig: denoiser_input 'embedding' takes no flat preconditioning skip (a "
                             "Gaussian posterior in principal-log state coordinates); set precondition: false or "
                             "skip: tangent")
        if self.denoiser_input != "state" and self.sigma_in_data_std:
            raise ValueError("ScoreHeadConfig: denoiser_input 'embedding' standardizes the embedding by the noise "
                             "level itself; sigma_in_data_std must be false")


class ScoreMatchingHead(ActionHead):
    """Denoising score matching on states of a chunk; the geometry decides how states are noised."""

    def __init__(
        self, cfg: ScoreHeadConfig, feature_dim: int, action_stats: DimensionStatistics,
        geometry: ActionGeometry | None = None, state_stats: StateStatistics | None = None,
        target_states: torch.Tensor | None = None,
    ) -> None:
        """``target_states`` (N, H, state_dim) or (N, state_dim): clean training states; they give the
        embedding statistics and the "marginal" prior's bank (without them: Gaussian draws of the action
        statistics, :func:`default_target_states`)."""
        self.name = cfg.name
        super().__init__(feature_dim, cfg.chunk_size)
        if action_stats.dim != ACTION_DIM:
            raise ValueError(f"{cfg.name} head: action statistics have {action_stats.dim} dims, expected {ACTION_DIM}")
        self.cfg = cfg
        self.geometry = geometry if geometry is not None else build_geometry(cfg.geometry, rot_scale=cfg.rot_scale)
        self.state_dim = self.geometry.state_dim
        self.schedule = build_schedule(cfg.schedule, cfg.sigma_min, cfg.sigma_max)
        embed = cfg.denoiser_input != "state"
        self.denoiser = ChunkDenoiser(
            feature_dim, cfg.chunk_size, cfg.width, cfg.num_layers, cfg.num_attention_heads,
            cfg.mlp_ratio, cfg.noise_embedding_dim, twist_dim=self.state_dim,
            input_dim=(12 if cfg.denoiser_input == "pose_embedding" else self.geometry.embedding_dim) if embed
            else self.state_dim, conditioning=cfg.conditioning,
        )
        self.gripper = GripperClassifier(feature_dim, cfg.gripper_hidden_dim)
        if state_stats is None:
            state_stats = default_state_statistics(self.geometry, action_stats, cfg.target)
        if state_stats.dim != self.state_dim:
            raise ValueError(f"{cfg.name} head: state_stats have {state_stats.dim} dims, the {self.geometry.name} "
                             f"geometry's state has {self.state_dim}")
        # Saved under the original names, so policy directories written before the state geometries load.
        self.register_buffer("twist_mean", torch.as_tensor(state_stats.mean, dtype=torch.float32))
        self.register_buffer("twist_std", torch.as_tensor(state_stats.std, dtype=torch.float32))
        tangent = cfg.precondition and cfg.skip == "tangent"
        if embed or cfg.prior == "marginal" or tangent:
            states = self._training_states(action_stats, target_states)
            if tangent:  # the skip's centre (the group mean) and the tangent spread around it
                flat = states.reshape(-1, self.state_dim)
                center = self.geometry.mean(flat)
                spread = StateStatistics.from_states(self.geometry.relative(center, flat))
                self.register_buffer("skip_center", center.float())
                self.register_buffer("skip_std", torch.as_tensor(spread.std, dtype=torch.float32))
            if embed:
                es = embedding_statistics(self.geometry, states, self._embedding_target, self._pose_embedding)
                self.register_buffer("embed_mean", torch.as_tensor(es.mean, dtype=torch.float32))
                self.register_buffer("embed_std", torch.as_tensor(es.std, dtype=torch.float32))
            if cfg.prior == "marginal":
                self.register_buffer("prior_bank", self._bank(states))

    def _training_states(self, action_stats: DimensionStatistics, target_states: torch.Tensor | None) -> torch.Tensor:
        """Clean training states (N, H, D) float64 (the caller's, or Gaussian draws as i.i.d. chunk steps)."""
        h, d = self.chunk_size, self.state_dim
        if target_states is None:
            flat = default_target_states(self.geometry, action_stats, self.cfg.target)
            n = flat.shape[0] // h
            return flat[: n * h].reshape(n, h, d)
        x = torch.as_tensor(target_states).double()
        if x.dim() == 2:
            x = x[:, None]
        if x.dim() != 3 or x.shape[-1] != d or x.shape[1] not in (1, h):
            raise ValueError(f"{self.cfg.name} head: target_states must be (N, {h}, {d}) or (N, {d}), "
                             f"got {tuple(x.shape)}")
        return x.expand(-1, h, -1) if x.shape[1] != h else x

    def _bank(self, states: torch.Tensor) -> torch.Tensor:
        """The "marginal" prior's bank: the first ``prior_bank_size`` training states (repeated if fewer)."""
        size = self.cfg.prior_bank_size
        reps = -(-size // states.shape[0])
        return states.repeat(reps, 1, 1)[:size].float().contiguous()

    @property
    def _embedding_target(self) -> str | None:
        """The target whose executed translation the embedding carries (None: the geometry's own embedding)."""
        return self.cfg.target if self.cfg.denoiser_input in ("executed_embedding", "pose_embedding") else None

    @property
    def _pose_embedding(self) -> bool:
        return self.cfg.denoiser_input == "pose_embedding"

    @property
    def noise_geometry(self) -> ActionGeometry | ScaledNoiseGeometry:
        """The geometry the noise runs through (scaled per dim by the data std with ``sigma_in_data_std``)."""
        return ScaledNoiseGeometry(self.geometry, self.twist_std) if self.cfg.sigma_in_data_std else self.geometry

    # ------------------------------------------------------------------ network
    def encode(self, features: torch.Tensor) -> torch.Tensor:
        """Per-step conditioning from the features: the only pass over the F-wide features (cache it)."""
        return self.denoiser.encode(features.to(self.param_dtype))

    def _levels(self, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(a, s, s n) at times t (B,), shaped to broadcast against (B, H, D)."""
        a, s = self.schedule.coefficients(t.float())
        a, s = a[:, None, None], s[:, None, None]
        return a, s, (s * self.twist_std if self.cfg.sigma_in_data_std else s)

    def denoise(self, cond: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Predicted noise ``z_hat (B, H, state_dim)`` (float32) at diffusion times ``t (B,)``.

        Input ``state``: ``(x_t - a mu) / sqrt(a^2 std^2 + (s n)^2)`` per state dim. Input ``embedding``: the
        same standardization applied to ``geometry.embed(x_t)`` (continuous and one-to-one) with the clean
        embedding's statistics. With ``precondition`` the output is a skip plus a scaled residual: ``flat`` in
        state coordinates (below), ``tangent`` in the geometry's own (:meth:`_tangent_skip`).
        """
        a, s, sn = self._levels(t)
        centered = x_t.float() - a * self.twist_mean
        var = (a * self.twist_std) ** 2 + sn**2
        if self.cfg.denoiser_input != "state":
            e = denoiser_embedding(self.geometry, x_t.float(), self._embedding_target, self._pose_embedding)
            x_in = (e - a * self.embed_mean) / torch.sqrt((a * self.embed_std) ** 2 + s**2)
        else:
            x_in = centered / torch.sqrt(var)
        c_noise = torch.log(s[:, 0, 0]) / 4.0
        out = self.denoiser(cond, x_in, c_noise).float()
        if not self.cfg.precondition:
            return out
        if self.cfg.skip == "tangent":
            return self._tangent_skip(x_t, a, sn, out)
        # z_hat = E[z | x_t] under a Gaussian prior on x0 (flat approximation) + a unit-scale residual.
        return sn * centered / var + (a * self.twist_std) / torch.sqrt(var) * out

    def _tangent_skip(self, x_t: torch.Tensor, a: torch.Tensor, sn: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """``z_hat = s d / var + (a std / sqrt var) N``, ``d`` = the geometry's own tangent coordinates of ``x_t`` at
        the data's (group) mean ``a m``: the flat skip written in each geometry's own coordinates (identical to it
        for the flat geometries), continuous wherever ``x_t`` is less than a half turn from the mean."""
        d = self.geometry.relative(a * self.skip_center, x_t.float())
        var = (a * self.skip_std) ** 2 + sn**2
        return sn * d / var + (a * self.skip_std) / torch.sqrt(var) * out

    def edm_weight(self, t: torch.Tensor) -> torch.Tensor:
        """EDM's weighting for noise prediction, ``var / (a std)^2`` per dim, (B, 1, state_dim)."""
        a, _, sn = self._levels(t)
        return 1.0 + (sn / (a * self.twist_std)) ** 2

    # ------------------------------------------------------------------ training
    def draw_training_noise(self, actions: torch.Tensor, generator: torch.Generator | None = None
                            ) -> tuple[torch.Tensor, torch.Tensor]:
        """The loss's random draws, ``t (B,)`` then ``z (B, H, state_dim)``, in that order from ``generator``
        (None: torch's global generator, as ``loss`` always drew them)."""
        batch, device = actions.shape[0], actions.device
        t = torch.rand(batch, device=device, generator=generator)
        z = torch.randn((batch, self.chunk_size, self.state_dim), device=device, generator=generator)
        return t, z

    def loss_terms(self, features: torch.Tensor, actions: torch.Tensor, t: torch.Tensor | None = None,
                   z: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The loss and its parts as tensors (no host sync: usable under ``torch.func.vmap``); ``t``, ``z``
        given: the noise of this evaluation (see :meth:`draw_training_noise`), else drawn here."""
        self.check_actions(features, actions)
        cfg, geo = self.cfg, self.noise_geometry
        x0 = target_to_state(self.geometry, actions.float(), cfg.target)
        if t is None or z is None:
            t, z = self.draw_training_noise(actions)
        x_t = forward_noise(geo, self.schedule, x0, z, t)
        z_hat = self.denoise(self.encode(features), x_t, t)
        err = (z_hat - z) ** 2
        if cfg.loss_weighting == "edm":
            err = err * self.edm_weight(t)
        if cfg.score_entry_weights == "dof" and geo.state_dim != 6:  # a 6-D state: the mean itself, bit for bit
            w = dof_entry_weights(geo, err.device)
            loss_score = (err * w).sum(-1).mean() / w.sum()
        else:
            loss_score = err.mean()
        a, s = self.schedule.coefficients(t)
        x0_hat_scaled = geo.clean_estimate(x_t, z_hat, s)  # estimates a_t x0 (= x0 for ve)
        a = a[:, None, None]
        if cfg.pos_loss_coordinates == "executed":  # the executed position, the same quantity for every geometry
            p_hat = executed_translation(self.geometry, x0_hat_scaled / a, cfg.target)
            loss_pos = ((a * (p_hat - executed_translation(self.geometry, x0, cfg.target))) ** 2).mean()
        else:
            tr = self.geometry.translation
            loss_pos = ((x0_hat_scaled[..., tr] - a * x0[..., tr]) ** 2).mean()
        logits = self.gripper(features.to(self.param_dtype))
        loss_grip = gripper_bce(logits, actions)
        loss = cfg.lambda_score * loss_score + cfg.lambda_pos * loss_pos + cfg.lambda_gripper * loss_grip
        return {"loss": loss, "loss_score": loss_score, "loss_pos": loss_pos, "loss_gripper": loss_grip,
                "gripper_acc": gripper_accuracy(logits.detach(), actions)}

    def loss(self, features: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        terms = self.loss_terms(features, actions)
        return terms["loss"], {k: float(v.detach()) for k, v in terms.items()}

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def sample_states(
        self,
        features: torch.Tensor,
        *,
        num_steps: int | None = None,
        generator: Generators = None,
        return_trajectory: bool = False,
        sampler: str | None = None,
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Clean state chunk ``(B, H, state_dim)`` (unprojected, unclipped) and the K clean estimates if asked."""
        self.check_features(features)
        k = self.check_num_steps(self.cfg.num_inference_steps if num_steps is None else num_steps,
                                 f"{self.name} head")
        sampler = sampler or self.cfg.sampler
        if sampler not in SAMPLERS:
            raise ValueError(f"{self.name} head: unknown sampler {sampler!r}; expected one of {sorted(SAMPLERS)}")
        cond = self.encode(features)  # once per chunk, reused by all K steps
        batch = features.shape[0]
        return SAMPLERS[sampler](
            self.noise_geometry, self.schedule, lambda x, t: self.denoise(cond, x, t),
            (batch, self.chunk_size, self.state_dim), num_steps=k, generator=generator, device=features.device,
            return_trajectory=return_trajectory, **self.sampler_prior(),
        )

    def sampler_prior(self) -> dict[str, torch.Tensor]:
        """The sampler's keyword arguments for this head's prior (none for ``standard``)."""
        if self.cfg.prior == "data":  # prior_std in units of the noise: std / n
            n = self.twist_std if self.cfg.sigma_in_data_std else torch.ones_like(self.twist_std)
            return {"prior_mean": self.twist_mean, "prior_std": self.twist_std / n}
        if self.cfg.prior == "marginal":
            return {"prior_bank": self.prior_bank}
        return {}

    sample_twists = sample_states  # the name before the state geometries (a twist is a 6-D state)

    @torch.no_grad()
    def predict(
        self,
        features: torch.Tensor,
        *,
        num_steps: int | None = None,
        generator: Generators = None,
        return_trajectory: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        x0, trajectory = self.sample_states(
            features, num_steps=num_steps, generator=generator, return_trajectory=return_trajectory
        )
        pose = state_to_target(self.geometry, x0, self.cfg.target)
        grip = gripper_to_libero(self.gripper(features.to(self.param_dtype)))
        chunk = torch.cat([pose, grip[..., None]], dim=-1)
        return (chunk, trajectory) if return_trajectory else chunk


def dof_entry_weights(geometry: ActionGeometry, device: torch.device | None = None) -> torch.Tensor:
    """Per state entry: 1 for the 3 translation entries, ``3 / (state_dim - 3)`` for the rotation's."""
    w = torch.full((geometry.state_dim,), 3.0 / (geometry.state_dim - 3), device=device)
    w[geometry.translation] = 1.0
    return w


def build_score_head(cfg: ScoreHeadConfig, feature_dim: int, action_stats: DimensionStatistics,
                     state_stats: StateStatistics | None = None,
                     target_states: torch.Tensor | None = None) -> ScoreMatchingHead:
    return ScoreMatchingHead(cfg, feature_dim, action_stats, state_stats=state_stats, target_states=target_states)

"""The head registry: ``build_head(cfg, feature_dim, action_stats)`` is ``HEADS[cfg.name](...)``.

A head config is one of the config dataclasses (``HeadConfig``), typed from a dict (YAML, a policy's
``config.json``) by :func:`head_config_from_dict`; the ``name`` picks both the config class and the
builder, so a saved config rebuilds the same head. :func:`head_config_for_policy` is how a policy
types its head: the head's chunk size follows the policy's, or disagreeing with it is an error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vla_lie_head.contract import check_equal
from vla_lie_head.heads.base import ActionHead
from vla_lie_head.heads.l1 import L1HeadConfig, build_l1_head
from vla_lie_head.heads.score import ScoreHeadConfig, build_score_head
from vla_lie_head.heads.targets import StateStatistics
from vla_lie_head.normalization import DimensionStatistics
from vla_lie_head.utils.config import from_dict

HeadConfig = L1HeadConfig | ScoreHeadConfig

SCORE_HEADS = ("euclidean", "lie", "so3xr3", "rotmat9", "rot6d")  # one class, one geometry each
HEADS: dict[str, Callable[..., ActionHead]] = {"l1": build_l1_head, **{n: build_score_head for n in SCORE_HEADS}}
HEAD_CONFIGS: dict[str, type] = {"l1": L1HeadConfig, **{n: ScoreHeadConfig for n in SCORE_HEADS}}
HEAD_CONFIG_TYPES = (L1HeadConfig, ScoreHeadConfig)


def _check_name(name: Any, where: str) -> str:
    if name not in HEADS:
        raise KeyError(f"{where}: unknown head {name!r}; expected one of {sorted(HEADS)}")
    return name


def head_config_from_dict(d: dict[str, Any] | HeadConfig, where: str = "head") -> HeadConfig:
    """The config dataclass named by ``d['name']``, strictly (an unknown key raises naming it).

    A config that is already typed is returned as it is.
    """
    if isinstance(d, HEAD_CONFIG_TYPES):
        return d
    if not isinstance(d, dict):
        raise TypeError(f"{where}: a head config must be a mapping with a 'name' key, got {type(d).__name__}")
    if "name" not in d:
        raise KeyError(f"{where}: a head config needs a 'name' key, one of {sorted(HEADS)}")
    name = _check_name(d["name"], f"{where}.name")
    return from_dict(HEAD_CONFIGS[name], d, where=f"{where} ({name})")


def head_config_for_policy(head: dict[str, Any] | HeadConfig, chunk_size: int,
                           where: str = "policy.head") -> HeadConfig:
    """A policy's typed head config: a mapping without ``chunk_size`` takes the policy's; any other
    chunk size is refused here, at construction, naming both values (not at the first forward pass)."""
    if isinstance(head, dict):
        head = head_config_from_dict({"chunk_size": chunk_size, **head}, where)
    elif not isinstance(head, HEAD_CONFIG_TYPES):
        raise TypeError(f"{where}: expected a head config (a mapping with a 'name', or one of "
                        f"{[t.__name__ for t in HEAD_CONFIG_TYPES]}), got {type(head).__name__}")
    check_equal(where, "chunk_size", head.chunk_size, chunk_size, "policy.chunk_size")
    return head


def build_head(cfg: dict[str, Any] | HeadConfig, feature_dim: int, action_stats: DimensionStatistics,
               state_stats: StateStatistics | None = None, target_states: Any = None) -> ActionHead:
    """Build the head ``cfg`` names for features of width ``feature_dim`` (``7 D``) and these statistics.

    ``state_stats`` (score heads only): exact state-space statistics of the training targets
    (``heads.targets.state_statistics``); without them a score head derives them from ``action_stats``.
    ``target_states`` (score heads only): clean training states (embedding statistics, "marginal" prior bank).
    """
    if isinstance(cfg, dict):
        cfg = head_config_from_dict(cfg)
    if not isinstance(cfg, HEAD_CONFIG_TYPES):
        raise TypeError(f"build_head: cfg must be a dict or a head config dataclass, got {type(cfg).__name__}")
    name = _check_name(cfg.name, "build_head")
    if state_stats is None and target_states is None:
        return HEADS[name](cfg, int(feature_dim), action_stats)
    if not isinstance(cfg, ScoreHeadConfig):
        raise TypeError(f"build_head: state_stats / target_states apply to the score heads only, not {name!r}")
    return HEADS[name](cfg, int(feature_dim), action_stats, state_stats=state_stats, target_states=target_states)

"""Stable-Baselines3's face of the batched core: :class:`CollectorSB3VecEnv`, an SB3 ``VecEnv``.

SB3 takes only its own ``VecEnv`` (``PPO("MlpPolicy", venv)``); its ``make_vec_env`` builds one
of N separate Python envs.  This adapter is SB3's ``VecEnv`` over one
:class:`~uavswarm.vector.CollectorVectorEnv` (N collector episodes as the rows of one ``Core``,
``AutoresetMode.SAME_STEP``, which is SB3's own convention), so a step of all N sub-envs is one
vectorised core step::

    from stable_baselines3 import PPO
    from uavswarm.sb3 import CollectorSB3VecEnv

    venv = CollectorSB3VecEnv(64, intruders=3)        # WorldConfig fields, policies=, agent=
    model = PPO("MlpPolicy", venv, seed=0).learn(100_000)

What SB3 reads is what its ``DummyVecEnv`` over ``Monitor``-wrapped envs gives: on the step a
sub-env's episode ends, ``dones[b]`` is True, the observation is the next episode's first,
``infos[b]["terminal_observation"]`` the last one, ``infos[b]["TimeLimit.truncated"]`` True
when the horizon cut it (a time limit; SB3 then bootstraps), and ``infos[b]["episode"]`` its
return ``r``, length ``l`` and wall time ``t`` (what SB3 logs as ``rollout/ep_rew_mean``).
Every info also holds the env's keys (``uavswarm.INFO_KEYS``: ``cause``, ``data_collected``...).
``seed(s)`` (SB3 calls it for ``PPO(seed=s)``) seeds the next ``reset()``: sub-env b plays the
episode seed s + b, as ``CollectorVectorEnv.reset(seed=s)``.  ``env_method``/``get_attr`` reach
the one underlying vector env (the same object for every index).

Importing this module imports ``stable_baselines3`` (``pip install -e ".[sb3]"``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .config import ConfigError
from .swarm_env import INFO_KEYS
from .vector import CollectorVectorEnv


class CollectorSB3VecEnv(VecEnv):
    """N collector sub-envs as an SB3 ``VecEnv``, stepped by one batched core (module docstring).

    Args:
        num_envs: N.
        **kwargs: :class:`~uavswarm.vector.CollectorVectorEnv` arguments (``policies``,
            ``agent``, ``render_mode``, WorldConfig fields, ``tasks``, ...), except
            ``autoreset_mode`` (SB3's convention is ``SAME_STEP``).
    """

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        if "autoreset_mode" in kwargs:
            raise ConfigError("CollectorSB3VecEnv resets in the same step, as SB3 does: give no "
                              "autoreset_mode")
        self.venv = CollectorVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                                       **kwargs)
        """The Gymnasium vector env (one ``Core``) this adapter steps."""
        self._actions: np.ndarray | None = None
        self._started = np.zeros(self.venv.num_envs)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)

    # ------------------------------------------------------------------ the VecEnv API
    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, _ = self.venv.reset(seed=None if seed is None else [int(s) for s in self._seeds])
        self._reset_seeds()
        self._started[:] = time.perf_counter()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.shape == (self.num_envs, 1):  # SB3 gives Discrete actions as [N] (or [N, 1])
            a = a[:, 0]
        self.venv.check_actions(a)
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, term, trunc, infos = self.venv.step(actions)
        dones = term | trunc
        out = self._per_env(infos)
        now = time.perf_counter()
        for b in np.flatnonzero(dones):
            final = infos["final_info"]
            out[b] = {k: _item(final[k][b]) for k in INFO_KEYS}
            out[b]["terminal_observation"] = infos["final_obs"][b]
            out[b]["TimeLimit.truncated"] = bool(trunc[b] and not term[b])
            out[b]["episode"] = {"r": float(final["episode_return"][b]),
                                 "l": int(final["t"][b]), "t": round(now - self._started[b], 6)}
            self._started[b] = now
        return obs, rewards.astype(np.float32), dones, out

    def _per_env(self, infos: dict) -> list[dict]:
        cols = {k: infos[k] for k in INFO_KEYS}
        return [{k: _item(v[b]) for k, v in cols.items()} for b in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def render(self, mode: str | None = None):
        """The first sub-env's frame (``render_mode="rgb_array"``), as SB3's ``render``."""
        if mode not in (None, self.render_mode):
            raise ValueError(f"render(mode={mode!r}): this env renders {self.render_mode!r}")
        frames = self.venv.render()
        return None if frames is None else frames[0]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    # ------------------------------------------------------------------ attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        list(self._get_indices(indices))  # checks them
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No sub-env is a wrapped Gymnasium env (SB3 asks whether a ``Monitor`` is there:
        the episode statistics come in the infos instead)."""
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        out = list(super()._get_indices(indices))
        bad = [i for i in out if not 0 <= int(i) < self.num_envs]
        if bad:
            raise IndexError(f"sub-env indices {bad} out of range [0, {self.num_envs})")
        return out

    def __repr__(self) -> str:
        return f"CollectorSB3VecEnv(num_envs={self.num_envs}, agent={self.venv.agent!r})"


def _item(v: Any) -> Any:
    """A numpy scalar as a Python one (arrays, e.g. ``position``, stay arrays)."""
    return v.item() if isinstance(v, np.generic) else v


__all__ = ["CollectorSB3VecEnv"]

"""TorchRL's ``PettingZooWrapper`` on the ParallelEnv, unchanged: one group per agent kind
(``datacollector``, ``intruder``) with its own specs, the infos and the global state as specs,
and a rollout across episodes (TorchRL resets inside it).

    pip install -e ".[torchrl]"
    python examples/torchrl_pettingzoo.py --steps 200

Every info is a number (``cause`` is an index into ``uavswarm.CAUSES``), so TorchRL's info
spec, which it builds from ``reset``'s infos, holds on every step.
"""

from __future__ import annotations

import argparse
import warnings

from torchrl.envs import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import uavswarm


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--intruders", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    with warnings.catch_warnings():  # TorchRL warns that it tests against pettingzoo 1.24.3
        warnings.simplefilter("ignore", UserWarning)
        env = PettingZooWrapper(uavswarm.parallel_env(intruders=args.intruders), use_mask=True,
                                return_state=True, seed=args.seed)
    check_env_specs(env)
    for group, agents in env.group_map.items():
        spec = env.observation_spec[group]
        print(f"group {group!r}: agents {agents}, observation {tuple(spec['observation'].shape)},"
              f" action Discrete({env.full_action_spec[group, 'action'].space.n})")
        print(f"  info keys: {sorted(spec['info'].keys())}")
    print(f"state: {tuple(env.observation_spec['state'].shape)}")
    td = env.rollout(args.steps, break_when_any_done=False)  # random actions
    ends = td["next", "datacollector", "done"].squeeze(-1)[:, 0]  # terminated or truncated
    causes = td["next", "datacollector", "info", "cause"][:, 0][ends].long().tolist()
    out = {"steps": td.batch_size[0], "episodes": int(ends.sum()),
           "causes": {uavswarm.CAUSES[c]: causes.count(c) for c in sorted(set(causes))},
           "collector_reward": float(td["next", "datacollector", "reward"].sum()),
           "intruder_reward": float(td["next", "intruder", "reward"].sum())}
    print(out)
    return out


if __name__ == "__main__":
    main()

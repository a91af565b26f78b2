#!/usr/bin/env python3
"""Does the safety critic of a fixed policy converge, and how fast? `safe-skills train` with the policy frozen.

    python tools/critic_convergence.py resume=CKPT train.max_iterations=N [OVERRIDES...]

Runs ``safe-skills train`` exactly as the CLI does (the same config, logging, checkpoints and stops), resumed from a
checkpoint of ``safe-skills train``, except that PPO's update leaves the skill policy, its value function and their
observation normalisers untouched: the rollouts keep coming from the checkpoint's policy while the discriminator,
the safety critic and lambda go on learning. ``SASD/mean_q_safe`` in the run's log then shows the critic's E[Q_safe]
converging on one fixed policy, to be compared with the failure return ``safe-skills eval``'s calibration measures
for the same checkpoint (``docs/eval.md``). Critic settings may be changed (e.g.
``algo.safety_critic.target_tau=0.2``); ``resume_allow_changes=true`` is added for that. Lambda keeps moving but
acts on nothing. Measured with it: ``docs/sasd.md``, "The critic lags".
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def frozen_policy_update(self) -> dict[str, float]:
    """PPO's update without its gradient steps: clear the rollout storage, report zero losses."""
    self.storage.clear()
    return {"value": 0.0, "surrogate": 0.0, "entropy": 0.0, "symmetry": 0.0}


def main(argv: list[str]) -> None:
    """Check the arguments, freeze PPO's update, run ``safe-skills train``."""
    if any(a in ("-h", "--help") for a in argv) or not argv:
        raise SystemExit(__doc__)
    if not any(a.startswith("resume=") and len(a) > len("resume=") for a in argv):
        raise SystemExit("critic_convergence: resume=CKPT is required (the policy whose critic is studied)")
    if not any(a.startswith("train.max_iterations=") for a in argv):
        raise SystemExit("critic_convergence: train.max_iterations=N is required (the checkpoint's iteration + the "
                         "iterations to run)")
    import rsl_rl.algorithms.ppo as ppo

    from safe_skills.cli import main as cli_main

    ppo.PPO.update = frozen_policy_update
    extra = [] if any(a.startswith("resume_allow_changes=") for a in argv) else ["resume_allow_changes=true"]
    cli_main(["train", *argv, *extra])


if __name__ == "__main__":
    main(sys.argv[1:])

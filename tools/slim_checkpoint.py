#!/usr/bin/env python3
"""Write a smaller copy of a safe-skills checkpoint, to bring it back from a GPU machine or to commit it.

    python tools/slim_checkpoint.py IN.pt OUT.pt --keep skills      # what `hrl` and `eval` need of a repertoire
    python tools/slim_checkpoint.py IN.pt OUT.pt --keep policy      # `skills` without the safety critic (to commit)
    python tools/slim_checkpoint.py IN.pt OUT.pt --keep resume      # everything but the optimiser states

``skills`` keeps the skill policy and the discriminator (phi) with their normalisers, the safety critic (for the
eval's calibration), the run config, the model settings and the fingerprint (about 5 MB at the default sizes, from
28 MB): `safe-skills hrl skills=OUT.pt` and
`safe-skills eval checkpoint=OUT.pt` read it; `resume=` does not. ``policy`` drops the safety critic too (about 1.7 MB):
`hrl` reads it, and `eval` runs without its calibration figure. ``resume`` keeps every network and lambda
but drops the optimiser states (a resume from it restarts Adam's moments). Reads with ``weights_only=True``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

POLICY_KEYS = ("actor_state_dict", "discriminator_state_dict", "run_config", "model_cfg", "fingerprint", "iter",
               "infos")  # what `safe-skills hrl` reads of a repertoire
REQUIRED_KEYS = POLICY_KEYS[:5]
SKILL_KEYS = (*POLICY_KEYS, "safety_critic_state_dict")  # the critic: for `safe-skills eval`'s calibration


def slim(payload: dict, keep: str) -> dict:
    """The entries of ``payload`` that ``keep`` (``skills``, ``policy`` or ``resume``) says to keep."""
    if keep in ("skills", "policy"):
        missing = [k for k in REQUIRED_KEYS if k not in payload]
        if missing:
            raise SystemExit(f"not a `safe-skills train` checkpoint: it lacks {missing}")
        keys = SKILL_KEYS if keep == "skills" else POLICY_KEYS
        return {k: payload[k] for k in keys if k in payload}
    return {k: v for k, v in payload.items() if "optimizer" not in k}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    parser.add_argument("--keep", choices=("skills", "policy", "resume"), default="skills")
    args = parser.parse_args()
    if not args.source.is_file():
        raise SystemExit(f"no checkpoint at {args.source}")
    payload = torch.load(args.source, map_location="cpu", weights_only=True)
    args.target.parent.mkdir(parents=True, exist_ok=True)
    torch.save(slim(payload, args.keep), args.target)
    print(f"{args.target}: iteration {payload.get('iter')}, {args.target.stat().st_size / 1e6:.1f} MB "
          f"(from {args.source.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)


if __name__ == "__main__":
    main()

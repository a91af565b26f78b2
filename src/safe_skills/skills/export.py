"""The skill policy pi(a|s,z) of a checkpoint as one standalone graph (ONNX or TorchScript), with a description.

The graph takes ``state`` (N, state_dim), the env's policy observation, and ``skill`` (N, skill_dim), z, and
returns ``action`` (N, num_actions): the policy's deterministic action (the mean of its Beta or Gaussian),
exactly what :meth:`FrozenSkills.act` returns and what the env receives. The policy's observation normaliser is
folded in. What the env then does with the action (clamp, impedance law, ...) is written to the description
beside the graph (``<file>.json`` and ``<file>.md``), with the constants the env applies.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path

import torch
from torch import nn

from safe_skills.skills.skill_policy import FrozenSkills, SkillCheckpoint
from safe_skills.skills.skill_sampler import sample_unit_sphere

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}
"""Export formats and the file suffix each one is written with."""
ONNX_OPSET = 18
INPUT_NAMES = ("state", "skill")
OUTPUT_NAME = "action"
CHECK_SAMPLES = 256
"""Random (state, skill) pairs on which the written file is compared with the library's actions."""


class SkillPolicyGraph(nn.Module):
    """(state, skill) -> action: the actor's deterministic action, normaliser included, on split inputs.

    ``policy`` is rsl-rl-lib's export copy of the actor (``MLPModel.as_onnx()`` or ``as_jit()``): observation
    normaliser, MLP and the distribution's deterministic output, on the concatenated [state, skill].
    """

    def __init__(self, skills: FrozenSkills, fmt: str) -> None:
        super().__init__()
        self.policy = skills.actor.as_onnx() if fmt == "onnx" else skills.actor.as_jit()
        self.eval()

    def forward(self, state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """The action of every row, shape (N, num_actions)."""
        return self.policy(torch.cat([state, skill], dim=-1))


def missing_packages(fmt: str) -> list[str]:
    """The Python packages that exporting to ``fmt`` needs and this environment lacks."""
    needed = ("onnx", "onnxscript") if fmt == "onnx" else ()
    return [name for name in needed if importlib.util.find_spec(name) is None]


@contextlib.contextmanager
def _quiet_onnx_exporter() -> Iterator[None]:
    """Keep the ONNX exporter's progress lines, its optimiser's log and its warnings off the console."""
    loggers = [logging.getLogger(name) for name in ("torch.onnx", "onnxscript", "onnx_ir")]
    saved = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for logger, level in zip(loggers, saved):
            logger.setLevel(level)


def write_graph(graph: SkillPolicyGraph, fmt: str, path: Path, state_dim: int, skill_dim: int) -> None:
    """Write ``graph`` to ``path`` as one self-contained file: ONNX (opset 18, a dynamic batch axis) or
    TorchScript (``torch.jit.script``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "torchscript":
        torch.jit.script(graph).save(str(path))
        return
    batch = torch.export.Dim("batch")
    example = (torch.zeros(2, state_dim), torch.zeros(2, skill_dim))  # 2 rows: torch.export keeps a size 1 static
    with _quiet_onnx_exporter():
        torch.onnx.export(graph, example, str(path), input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME],
                          opset_version=ONNX_OPSET, dynamic_shapes={"state": {0: batch}, "skill": {0: batch}},
                          external_data=False, verbose=False)


def check_inputs(skills: FrozenSkills, samples: int = CHECK_SAMPLES, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random (state, skill) pairs like the ones the policy saw: states drawn around its normaliser's mean with
    its spread, skills uniform on the unit sphere (the training prior)."""
    generator = torch.Generator().manual_seed(seed)
    normalizer = skills.actor.obs_normalizer
    mean = getattr(normalizer, "mean", torch.zeros(skills.state_dim + skills.skill_dim))[: skills.state_dim]
    std = getattr(normalizer, "std", torch.ones(skills.state_dim + skills.skill_dim))[: skills.state_dim]
    state = mean.cpu() + std.cpu() * torch.randn(samples, skills.state_dim, generator=generator)
    return state, sample_unit_sphere(samples, skills.skill_dim, "cpu", generator)


def run_exported(path: Path, fmt: str, state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor | None:
    """The actions of the file at ``path`` on (state, skill): TorchScript through ``torch.jit.load``, ONNX
    through onnxruntime (``None`` when onnxruntime is not installed)."""
    if fmt == "torchscript":
        with torch.no_grad():
            return torch.jit.load(str(path), map_location="cpu")(state, skill)
    if importlib.util.find_spec("onnxruntime") is None:
        return None
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (action,) = session.run([OUTPUT_NAME], {"state": state.numpy(), "skill": skill.numpy()})
    return torch.from_numpy(action)


def describe(ckpt: SkillCheckpoint, skills: FrozenSkills, env, fmt: str, path: Path, max_error: float | None) -> dict:
    """The description written beside the graph: inputs, output, the action mapping of ``env`` (the checkpoint's
    scene, built by the caller) and where the graph came from (JSON-ready)."""
    state = env.describe_state()
    actions = env.describe_actions()
    distribution = ckpt.fingerprint.get("policy_distribution", "beta")
    normalizer = skills.actor.obs_normalizer
    return {
        "file": path.name,
        "format": fmt,
        "onnx_opset": ONNX_OPSET if fmt == "onnx" else None,
        "load_with": "onnxruntime.InferenceSession(file)" if fmt == "onnx" else "torch.jit.load(file)",
        "checkpoint": str(ckpt.path.resolve()),
        "iteration": ckpt.payload.get("iter"),
        "label": ckpt.label,
        "env": ckpt.fingerprint.get("env", "ambidex_box"),
        "inputs": {
            "state": {"shape": ["N", skills.state_dim], "names": state["names"], "meaning": state["meaning"],
                      **{k: v for k, v in state.items() if k not in ("names", "meaning")}},
            "skill": {"shape": ["N", skills.skill_dim],
                      "meaning": "the skill z, a unit vector (the prior draws it uniformly on the sphere); hold one "
                                 f"z for steps_per_skill = {ckpt.steps_per_skill} control steps, as in training"},
        },
        "output": {
            "action": {"shape": ["N", skills.num_actions], "names": actions["names"],
                       "meaning": f"the policy's deterministic action: the mean of its {distribution} distribution "
                                  + ("(inside (-1, 1))" if distribution == "beta" else "(not bounded: the env clamps "
                                                                                        "it to [-1, 1])")
                                  + "; the graph does not apply the env's action law below"},
        },
        "policy": {
            "distribution": distribution,
            "observation_normalizer": f"folded in: x = [state, skill] becomes (x - mean) / (std + {normalizer.eps:g}) "
                                      "first, with the mean and std of the training observations"
                                      if skills.actor.obs_normalization else "none",
            "normalizer_samples": int(normalizer.count) if hasattr(normalizer, "count") else None,
            "hidden_dims": list(ckpt.fingerprint.get("policy_hidden_dims", [])),
        },
        "skill": {"dim": skills.skill_dim, "steps_per_skill": ckpt.steps_per_skill,
                  "episode_length": ckpt.episode_length,
                  "note": "phi (for goal skills z = normalise(phi(g) - phi(s))) is not part of this graph"},
        "action_mapping": actions,
        "check": {"samples": CHECK_SAMPLES, "max_abs_difference": max_error,
                  "against": "FrozenSkills.act (the library's deterministic actions) on random (state, skill)"},
    }


def _markdown(d: dict) -> str:
    """A human-readable version of :func:`describe`'s dict."""
    state, skill, action, mapping = d["inputs"]["state"], d["inputs"]["skill"], d["output"]["action"], \
        d["action_mapping"]
    lines = [
        f"# Skill policy `{d['file']}` ({d['format']})",
        "",
        f"From `{d['checkpoint']}` (iteration {d['iteration']}, {d['label']}, env `{d['env']}`). "
        f"Load it with `{d['load_with']}`.",
        "",
        "## Inputs and output",
        "",
        "| name | shape | meaning |",
        "|---|---|---|",
        f"| `state` | (N, {state['shape'][1]}) | {state['meaning']} |",
        f"| `skill` | (N, {skill['shape'][1]}) | {skill['meaning']} |",
        f"| `action` (output) | (N, {action['shape'][1]}) | {action['meaning']} |",
        "",
        f"The policy's observation normaliser is {d['policy']['observation_normalizer']}.",
        "",
        "State entries, in order: " + ", ".join(f"`{n}`" for n in state["names"]) + ".",
        "",
        "Action entries, in order: " + ", ".join(f"`{n}`" for n in action["names"]) + ".",
        "",
        "## What the env does with the action",
        "",
        f"Type `{mapping['type']}`: {mapping['clamp']}; {mapping['law']}.",
        "",
        "| constant | value |",
        "|---|---|",
    ]
    for key, value in mapping.items():
        if key in ("names", "type", "clamp", "law"):
            continue
        shown = ", ".join(f"{v:.6g}" for v in value) if isinstance(value, list) else value
        lines.append(f"| `{key}` | {shown} |")
    extra = {k: v for k, v in state.items() if k not in ("shape", "names", "meaning", "joint_names")}
    if extra:
        lines += ["", "Constants of the state's joint entries (per joint, in the order of the action entries):", "",
                  "| constant | value |", "|---|---|"]
        lines += [f"| `{k}` | {', '.join(f'{v:.6g}' for v in value)} |" for k, value in extra.items()]
    lines += ["", "## Use", "", "```python"]
    if d["format"] == "onnx":
        lines += ["import numpy as np, onnxruntime", f"session = onnxruntime.InferenceSession({d['file']!r})",
                  "(action,) = session.run(['action'], {'state': state.astype(np.float32), "
                  "'skill': skill.astype(np.float32)})"]
    else:
        lines += ["import torch", f"policy = torch.jit.load({d['file']!r})",
                  "action = policy(state, skill)  # float32 tensors (N, state_dim), (N, skill_dim)"]
    lines += ["```"]
    check = d["check"]
    lines += ["", "## Check", ""]
    if check["max_abs_difference"] is None:
        lines.append("Not compared with the library (onnxruntime is not installed).")
    else:
        lines.append(f"On {check['samples']} random (state, skill) pairs the file's actions differ from "
                     f"`FrozenSkills.act` by at most {check['max_abs_difference']:.3g}.")
    return "\n".join(lines) + "\n"


def description_paths(path: Path) -> tuple[Path, Path]:
    """Where the description of the graph at ``path`` goes: ``<file>.json`` and ``<file>.md`` beside it."""
    return path.with_name(path.name + ".json"), path.with_name(path.name + ".md")


def export_skill_policy(ckpt: SkillCheckpoint, env, fmt: str, path: Path) -> dict:
    """Write the skill policy of ``ckpt`` to ``path`` in ``fmt`` and its description beside it; ``env`` is the
    checkpoint's scene (any world count), which says how its observation is built and what its action does.

    The written file is reloaded and compared with :meth:`FrozenSkills.act` on random inputs. Returns the
    description (its ``check.max_abs_difference`` is ``None`` where onnxruntime is missing)."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: expected one of {', '.join(FORMATS)}")
    skills = FrozenSkills(ckpt, "cpu")
    graph = SkillPolicyGraph(skills, fmt)
    write_graph(graph, fmt, path, skills.state_dim, skills.skill_dim)
    state, skill = check_inputs(skills)
    exported = run_exported(path, fmt, state, skill)
    max_error = None if exported is None else float((exported - skills.act(state, skill)).abs().max())
    description = describe(ckpt, skills, env, fmt, path, max_error)
    json_path, md_path = description_paths(path)
    json_path.write_text(json.dumps(description, indent=1) + "\n")
    md_path.write_text(_markdown(description))
    return description

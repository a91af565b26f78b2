"""``safe-skills export``: the skill policy of a checkpoint as one ONNX or TorchScript graph (state, skill) -> action.

This module checks the settings, finds the file names and builds the checkpoint's scene (one world, on the CPU)
for the description of its observation and action law; the graph and the description are made by
``safe_skills.skills.export``."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import make_env
from safe_skills.commands.report import shown_path
from safe_skills.config_utils import ConfigError, require
from safe_skills.runners.checkpoints import checkpoint_in


def checkpoint_path(cfg: DictConfig) -> Path:
    """The checkpoint to export: ``checkpoint``, or a run directory's ``checkpoints/latest.pt``."""
    if not cfg.checkpoint:
        raise ConfigError("checkpoint=null is not allowed: pass checkpoint=PATH (a checkpoint of `safe-skills train` "
                          "or its run directory)")
    return checkpoint_in(Path(str(cfg.checkpoint)).expanduser())


def output_path(cfg: DictConfig, run_dir: Path) -> Path:
    """The file to write: ``output``, else ``policy.onnx`` / ``policy.pt`` in the run directory (``RUN/export``)."""
    from safe_skills.skills.export import FORMATS

    suffix = FORMATS[cfg.format]
    if not cfg.output:
        return Path(run_dir) / f"policy{suffix}"
    path = Path(str(cfg.output)).expanduser()
    require(path.suffix == suffix and not path.is_dir(), "output", str(cfg.output),
            f"a file path ending in {suffix} for format={cfg.format}")
    return path


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator: the format, the output name and that the checkpoint is readable."""
    from safe_skills.skills.export import FORMATS
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    require(cfg.format in FORMATS, "format", cfg.format, " or ".join(FORMATS))
    output_path(cfg, Path("."))
    read_skill_checkpoint(checkpoint_path(cfg))
    if cfg.format == "onnx":
        from safe_skills.skills.export import missing_packages

        missing = missing_packages("onnx")
        if missing:
            raise ConfigError(f"format=onnx needs the Python packages {' and '.join(missing)}: pip install "
                              f"{' '.join(missing)} (or use format=torchscript)")


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Export the checkpoint's skill policy; write the graph and its ``.json``/``.md`` description; say where."""
    from safe_skills.skills.export import description_paths, export_skill_policy
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    validate(cfg)
    ckpt = read_skill_checkpoint(checkpoint_path(cfg))
    out = output_path(cfg, run_dir)
    run_cfg = OmegaConf.create(ckpt.run_config)
    run_cfg.env.num_envs = 1  # one world is enough to read the observation layout and the action law's constants
    print(f"[export] {ckpt.label}: {ckpt.path} (iteration {ckpt.payload.get('iter')}), env "
          f"{run_cfg.env.get('name', 'ambidex_box')}: building its scene (1 world, CPU) for the action law", flush=True)
    env = make_env(run_cfg, "cpu", seed=0)
    described = export_skill_policy(ckpt, env, cfg.format, out)
    state, skill = described["inputs"]["state"]["shape"][1], described["inputs"]["skill"]["shape"][1]
    action = described["output"]["action"]["shape"][1]
    json_path, md_path = description_paths(out)
    error = described["check"]["max_abs_difference"]
    checked = ("not compared with the library (onnxruntime is not installed)" if error is None else
               f"its actions differ from the library's by at most {error:.1e} on {described['check']['samples']} "
               "random inputs")
    print(f"[export] wrote {shown_path(out)} ({cfg.format}): inputs state (N, {state}) and skill (N, {skill}), "
          f"output action (N, {action}), the policy's mean action ({described['action_mapping']['type']} action "
          f"law, see the description); {checked}\n"
          f"[export] input layout, action mapping and its constants: {shown_path(json_path)}, {shown_path(md_path)}",
          flush=True)
    return described

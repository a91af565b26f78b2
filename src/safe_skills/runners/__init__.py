"""Training loops: rsl-rl-lib's OnPolicyRunner with safe checkpoints, resume and SASD logging, budgets
(``budget``), clean stops on SIGINT/SIGTERM (``stop_signals``) and a guard against NaN and Inf (``finite_guard``).

``SASDRunner`` is imported lazily: it pulls in rsl-rl-lib, which takes seconds to import, and the command
line checks its config (and reads checkpoints) before that.
"""

from safe_skills.runners.checkpoints import CheckpointError, load_checkpoint, save_checkpoint

__all__ = ["CheckpointError", "SASDRunner", "load_checkpoint", "save_checkpoint"]


def __getattr__(name: str):
    if name == "SASDRunner":
        from safe_skills.runners.sasd_runner import SASDRunner

        return SASDRunner
    raise AttributeError(name)

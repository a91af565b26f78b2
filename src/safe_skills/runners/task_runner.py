"""The runner of `safe-skills hrl`: the SASD runner with a task-centred progress line."""

from __future__ import annotations

from safe_skills.runners.progress import Field, format_number
from safe_skills.runners.sasd_runner import SASDRunner


class TaskRunner(SASDRunner):
    """The SASD runner (atomic checkpoints, resume, Ctrl-C save) for a downstream task (HRL or SafeRL)."""

    tag = "[hrl]"
    episode_length_key = "task.episode_length"
    value_warmup_until = 0
    """Iterations up to this one update the value function only: the policy's parameters are frozen and the
    learning rate fixed (``algo.goal_map.value_warmup``), so that the first policy updates of a policy that starts
    from the learned map see advantages of a fitted critic rather than of a random one."""

    def _checked_update(self) -> dict:
        """The update; during the value warm-up with the policy frozen and the learning-rate schedule off."""
        if self.completed_iterations + 1 > self.value_warmup_until:
            return super()._checked_update()
        schedule = self.alg.schedule
        self.alg.actor.requires_grad_(False)
        self.alg.schedule = "fixed"  # the adaptive schedule would read a KL of 0 and raise the rate
        try:
            return super()._checked_update()
        finally:
            self.alg.schedule = schedule
            self.alg.actor.requires_grad_(True)

    def env_safety_stats(self) -> dict:
        """The env's safety statistics and the task's episode outcomes (success, final errors, reward per step)."""
        return {**super().env_safety_stats(), **self.env.outcomes.log()}

    def progress_fields(self, stats: dict, short: bool) -> list[Field]:
        """Task reward per step, success and safety rate (and lambda with SafeRL's safety term); in the
        summary lines also every other entry of the algorithm's ``iteration_stats``."""
        log = self.env.outcomes.log()
        fields = [("task reward/step", format_number(float(log["Task/mean_reward_per_step"]))),
                  ("success", format_number(float(log["Task/success_rate"]), 3)), self._safety_field(short)]
        if "SASD/lambda" in stats:
            fields.append(("lambda", format_number(stats["SASD/lambda"], 3)))
        if not short:
            fields += self._other_stats(stats, {"SASD/lambda"})
        return fields

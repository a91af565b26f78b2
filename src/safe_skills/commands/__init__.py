"""The ``safe-skills`` sub-commands; each module exposes ``run(cfg: DictConfig) -> None``."""

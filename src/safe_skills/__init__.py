"""safe-skills: safety-aware unsupervised skill discovery (SASD) on Newton/Warp and rsl-rl-lib."""

__version__ = "0.1.0"

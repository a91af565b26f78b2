"""Judging a trained skill repertoire: rollouts under composition schemes, metrics, plots, animations."""

# safe-skills export: the skill policy pi(a|s,z) of a checkpoint as one graph (state, skill) -> action, with its
# observation normaliser folded in, and a description of the inputs and of the env's action law (docs/export.md).
defaults:
  - _self_
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

checkpoint: null      # a checkpoint of `safe-skills train` (.pt), or its run directory (uses checkpoints/latest.pt)
format: onnx          # onnx (opset 18) or torchscript
output: null          # the file to write (.onnx / .pt); null: RUN/export/policy.onnx (or policy.pt) beside the run

hydra:
  run:
    # the output's directory; by default RUN/export for checkpoint=RUN/checkpoints/latest.pt
    dir: ${export_dir:${checkpoint},${output}}
  sweep:
    dir: runs/export-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sweep_subdir:${hydra:job.num},${hydra:overrides.task}}  # e.g. 0_format-onnx
  job:
    chdir: false

#!/usr/bin/env bash
# Re-split the GPU bundle of ../shared/gpu/pack.sh (.gpu/part1, .gpu/part2: two ~58 MiB halves) into three
# ~40 MiB thirds, for when the working tree (tracked files, ~7 MB with docs/img and results/checkpoints) no
# longer fits beside a half in one 64 MiB transfer. Writes .gpu/third1..3; the device calls are then:
#   1. bash .gpu/third1/stash.sh          carry [".gpu/third1"], timeout 60
#   2. bash .gpu/third2/stash.sh          carry [".gpu/third2"], timeout 60
#   3. source .gpu/third3/setup.sh && <command>    carry [".gpu/third3"]
# and later calls on the same warm machine: source /tmp/gpu-stash/setup.sh && <command> (as with the halves).
set -euo pipefail
[[ -f .gpu/part1/bundle.aa && -f .gpu/part2/bundle.ab ]] || { echo "no bundle: run bash ../shared/gpu/pack.sh first" >&2; exit 2; }
rm -rf .gpu/third1 .gpu/third2 .gpu/third3 .gpu/thirds && mkdir -p .gpu/thirds .gpu/third1 .gpu/third2 .gpu/third3
size=$(( $(stat -c %s .gpu/part1/bundle.aa) + $(stat -c %s .gpu/part2/bundle.ab) ))
cat .gpu/part1/bundle.aa .gpu/part2/bundle.ab | split -b $(( (size + 2) / 3 )) - .gpu/thirds/piece.
i=0
for suffix in aa ab ac; do  # split's names for the three pieces, in order
  i=$((i + 1)); mv .gpu/thirds/piece.$suffix .gpu/third$i/piece.$i
done
rmdir .gpu/thirds
for i in 1 2; do
  printf '#!/usr/bin/env bash\nset -e\nmkdir -p /tmp/gpu-stash && cp "$(dirname "$0")"/piece.%s /tmp/gpu-stash/ && echo "third %s stashed"\n' "$i" "$i" > .gpu/third$i/stash.sh
done
sed -e 's#cat /tmp/gpu-stash/bundle.aa "$part2/bundle.ab"#cat /tmp/gpu-stash/piece.1 /tmp/gpu-stash/piece.2 "$part2/piece.3"#' \
    -e 's#/tmp/gpu-stash/bundle.aa#/tmp/gpu-stash/piece.2#' \
    -e 's#bash .gpu/part1/stash.sh.*carry \[\\".gpu/part1\\"\]#bash .gpu/third1/stash.sh then .gpu/third2/stash.sh, each with its carry#' \
    .gpu/part2/setup.sh > .gpu/third3/setup.sh
grep -q piece.3 .gpu/third3/setup.sh || { echo "setup.sh did not take the thirds: its format changed" >&2; exit 1; }
du -sh .gpu/third1 .gpu/third2 .gpu/third3

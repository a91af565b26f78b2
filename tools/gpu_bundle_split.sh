#!/usr/bin/env bash
# Re-split the GPU bundle of ../shared/gpu/pack.sh (.gpu/part1, .gpu/part2: two ~58 MiB halves) into PIECES equal
# pieces (default 4, ~29 MiB each), for when the working tree no longer fits beside a half in one 64 MiB transfer:
# every device call carries the tracked files too, so a piece plus the tree must stay under 64 MiB (with 4 pieces
# the tree may grow to ~34 MiB, with 3 to ~24 MiB). Writes .gpu/piece1..N; the device calls are then, back to back:
#   bash .gpu/piece1/stash.sh          carry [".gpu/piece1"], timeout 60     (and so on up to piece N-1)
#   source .gpu/pieceN/setup.sh && <command>    carry [".gpu/pieceN"]
# and later calls on the same warm machine: source /tmp/gpu-stash/setup.sh && <command> (as with the halves).
#   bash tools/gpu_bundle_split.sh [PIECES]
set -euo pipefail
n=${1:-4}
[[ "$n" =~ ^[2-9]$ ]] || { echo "PIECES must be a whole number from 2 to 9, got '$n'" >&2; exit 2; }
[[ -f .gpu/part1/bundle.aa && -f .gpu/part2/bundle.ab ]] || { echo "no bundle: run bash ../shared/gpu/pack.sh first" >&2; exit 2; }
rm -rf .gpu/piece[1-9] .gpu/third[1-3] .gpu/pieces && mkdir -p .gpu/pieces
size=$(( $(stat -c %s .gpu/part1/bundle.aa) + $(stat -c %s .gpu/part2/bundle.ab) ))
cat .gpu/part1/bundle.aa .gpu/part2/bundle.ab | split -b $(( (size + n - 1) / n )) - .gpu/pieces/piece.
mapfile -t made < <(ls .gpu/pieces/piece.* | sort)  # split's names (aa, ab, ...) sort in the order of the data
[ "${#made[@]}" -eq "$n" ] || { echo "split made ${#made[@]} pieces, not $n" >&2; exit 1; }
cats=""
for i in $(seq 1 "$n"); do
  mkdir -p .gpu/piece$i && mv "${made[$((i - 1))]}" .gpu/piece$i/piece.$i
  if [ "$i" -lt "$n" ]; then
    printf '#!/usr/bin/env bash\nset -e\nmkdir -p /tmp/gpu-stash && cp "$(dirname "$0")"/piece.%s /tmp/gpu-stash/ && echo "piece %s of %s stashed"\n' \
      "$i" "$i" "$n" > .gpu/piece$i/stash.sh
    cats="$cats /tmp/gpu-stash/piece.$i"
  fi
done
rmdir .gpu/pieces
last=$((n - 1))
sed -e "s#cat /tmp/gpu-stash/bundle.aa \"\$part2/bundle.ab\"#cat$cats \"\$part2/piece.$n\"#" \
    -e "s#/tmp/gpu-stash/bundle.aa#/tmp/gpu-stash/piece.$last#" \
    -e "s#bash .gpu/part1/stash.sh.*carry \[\\\\\".gpu/part1\\\\\"\]#bash .gpu/piece1/stash.sh up to .gpu/piece$last/stash.sh, each with its carry#" \
    .gpu/part2/setup.sh > .gpu/piece$n/setup.sh
grep -q "piece.$n" .gpu/piece$n/setup.sh || { echo "setup.sh did not take the pieces: its format changed" >&2; exit 1; }
du -sh .gpu/piece*

#!/usr/bin/env bash
# Make the figures that the README shows again, from scratch: the quick job of
# configs/quick.yaml, then `cylsweep fitmap` and `cylsweep worst` on it, all in a temporary
# directory, and copy the figures the README shows into docs/figures/quick/.
#
#   bash scripts/readme_figures.sh      # a minute or two on 2 cores
#
# It writes nothing else into the repository: the sweep file, the other maps, the certificate
# and the summaries stay in the temporary directory, which is removed at the end (also after a
# failure). If a command fails or a figure is missing, it stops with an error and leaves the
# figures in docs/figures/quick/ as they were.
# Set CYLSWEEP to use another command, e.g. CYLSWEEP=.venv/bin/cylsweep.
set -euo pipefail
cd "$(dirname "$0")/.."
cylsweep=${CYLSWEEP:-cylsweep}
dest=docs/figures/quick
# The figures the README shows, as the commands name them.
figures=(fitmap_min_input1.png worst_min_responses.png)

tmp=$(mktemp -d "${TMPDIR:-/tmp}/cylsweep-readme-figures.XXXXXX")
trap 'rm -rf "$tmp"' EXIT

step() { echo; echo "== $*"; }

step "sweep (configs/quick.yaml)"
$cylsweep run configs/quick.yaml -o "$tmp/quick.h5" -q

step "FIT maps"
$cylsweep fitmap "$tmp/quick.h5" -o "$tmp/out"

step "worst case"
$cylsweep worst "$tmp/quick.h5" -o "$tmp/out"

for name in "${figures[@]}"; do
    if [[ ! -s "$tmp/out/$name" ]]; then
        echo "error: $name was not produced (in the output of fitmap and worst)" >&2
        exit 1
    fi
done
mkdir -p "$dest"
for name in "${figures[@]}"; do
    cp "$tmp/out/$name" "$dest/$name"
done

echo
echo "done: ${figures[*]} written to $dest/"

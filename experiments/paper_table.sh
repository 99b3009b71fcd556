#!/usr/bin/env bash
# The results of docs/results.md: ours, the paper's four ablations (+ w/o BERT at our sentence encoder's size)
# and both baselines, trained with the same
# budget on the Bandai corpus and evaluated with one command.
#
#   experiments/paper_table.sh STORE OUT [EPOCHS] [JOBS]
#
# STORE: a `kinetext prepare --source bandai` store; OUT: runs, evaluator and the report go here.
# EPOCHS (default 12): every model's budget. JOBS (default 2): trainings at once, one thread each.
# Resumable: a run that finished is skipped, one that stopped is resumed from its latest checkpoint.
set -euo pipefail
store=${1:?usage: paper_table.sh STORE OUT [EPOCHS] [JOBS]}
out=${2:?usage: paper_table.sh STORE OUT [EPOCHS] [JOBS]}
epochs=${3:-12}
jobs=${4:-2}
cache=${KINETEXT_TEXT_CACHE:-$out/textcache}
mkdir -p "$out/logs"

kinetext features --store "$store" --cache "$cache" >"$out/logs/features-minilm.log" 2>&1
kinetext features --store "$store" --cache "$cache" --encoder glove >"$out/logs/features-glove.log" 2>&1

train() {  # name, extra arguments...
  local name=$1; shift
  [[ -f "$out/$name/DONE" ]] && return 0
  local resume=()
  [[ -f "$out/$name/latest.safetensors" ]] && resume=(--resume)
  echo "start $(date -u +%FT%TZ)" >>"$out/logs/$name.log"
  kinetext train --data "$store" --out "$out/$name" --preset cpu --epochs "$epochs" \
    --patience "$epochs" --text-cache "$cache" --threads 1 --no-progress "${resume[@]}" "$@" \
    >>"$out/logs/$name.log" 2>&1 && touch "$out/$name/DONE"
  echo "end $(date -u +%FT%TZ)" >>"$out/logs/$name.log"
}

evaluator() {
  [[ -f "$out/evaluator.safetensors" ]] && return 0
  kinetext evaluate --train-evaluator --data "$store" --out "$out/evaluator.safetensors" --text-cache "$cache" \
    --threads 1 --no-progress >"$out/logs/evaluator.log" 2>&1
}

runs=("evaluator" "train ours" "train wo-jt --ablation wo-jt" "train wo-2st --ablation wo-2st" "train wo-lo --ablation wo-lo"
      "train wo-bert --ablation wo-bert" "train wo-bert-sized --ablation wo-bert-sized"
      "train jl2p --model jl2p" "train lin --model lin")
for spec in "${runs[@]}"; do
  # shellcheck disable=SC2086
  $spec &
  while (( $(jobs -rp | wc -l) >= jobs )); do sleep 5; done
done
wait
for r in ours wo-jt wo-2st wo-lo wo-bert wo-bert-sized jl2p lin; do
  [[ -f "$out/$r/DONE" ]] || { echo "run $r did not finish: see $out/logs/$r.log" >&2; exit 1; }
done

kinetext evaluate "$out"/{ours,wo-jt,wo-2st,wo-lo,wo-bert,wo-bert-sized,jl2p,lin}/best.safetensors \
  --names "Ours" "w/o JT" "w/o 2-St" "w/o Lo" "w/o BERT" "w/o BERT (sized)" "JL2P" "Lin et al." \
  --data "$store" --split test --evaluator "$out/evaluator.safetensors" --text-cache "$cache" \
  --threads 1 --no-progress --out "$out/report"
# the same checkpoints with the official code's arithmetic, for placing next to the paper's numbers
kinetext evaluate "$out"/{ours,wo-jt,wo-2st,wo-lo,wo-bert,wo-bert-sized,jl2p,lin}/best.safetensors \
  --names "Ours" "w/o JT" "w/o 2-St" "w/o Lo" "w/o BERT" "w/o BERT (sized)" "JL2P" "Lin et al." --protocol ghosh2021-code \
  --mm-samples 0 --data "$store" --split test --evaluator "$out/evaluator.safetensors" --text-cache "$cache" \
  --threads 1 --no-progress --out "$out/report-code"

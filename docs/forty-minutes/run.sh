#!/usr/bin/env bash
# Every row of the table in docs/forty-minutes.md: one governor charge each, from the
# paper's validation start (SOC 0.3 = 3.600 V, 27 °C), SOC 0.8 target, 1.8C limit.
#
#   cargo build --release -p battery-sim && bash docs/forty-minutes/run.sh [OUT_DIR]
#
# run from the repository root; trajectories go to OUT_DIR (default runs/forty-minutes).
set -euo pipefail
out=${1:-runs/forty-minutes}
bin=target/release/battery-sim
dir=docs/forty-minutes
mkdir -p "$out"
i_max_a=111.5216298   # 1.8 x 61.956461 A
i_max_58_a=105.1146   # 1.8 x 58.397 A

# The base command of every row; a row's own --t0-k or --t-max-k replaces the base's.
base=(simulate --protocol governor --c-rate 1.8 --soc0 0.3)

# row NAME I_MAX_A FLAGS...: runs base + FLAGS and prints a table row: the flags, then
# time | shape | peak V | peak T.
row() {
    local name=$1 i_max=$2
    shift 2
    local flags=("$@") t_max=320.15
    [[ " ${flags[*]} " == *" --t-max-k "* ]] || flags=(--t-max-k 320.15 "${flags[@]}")
    [[ " ${flags[*]} " == *" --t0-k "* ]] || flags=(--t0-k 300.15 "${flags[@]}")
    for ((k = 0; k < ${#flags[@]} - 1; k++)); do
        [[ ${flags[k]} == --t-max-k ]] && t_max=${flags[k + 1]}
    done
    "$bin" "${base[@]}" "${flags[@]}" --out "$out/$name.csv" > /dev/null
    echo "| $name | \`${flags[*]}\` | $(python3 "$dir/shape.py" "$out/$name.csv" --i-max-a "$i_max" --t-max-k "$t_max") |"
}

echo "| row | flags after \`battery-sim ${base[*]}\` (and \`--out ROW.csv\`) | time to SOC target | shape (phase min) | peak V | peak T |"
echo "|---|---|---|---|---|---|"
row as-is "$i_max_a"
row defect-1 "$i_max_a" --params $dir/defect-cathode-diffusivity.toml
row defect-2 "$i_max_a" --params $dir/defect-ohmic-drop.toml
row defects-both "$i_max_a" --params $dir/defects-both.toml
row as-is-40C "$i_max_a" --t-max-k 313.15
row defect-1-40C "$i_max_a" --t-max-k 313.15 --params $dir/defect-cathode-diffusivity.toml
row defect-2-40C "$i_max_a" --t-max-k 313.15 --params $dir/defect-ohmic-drop.toml
row defects-both-40C "$i_max_a" --t-max-k 313.15 --params $dir/defects-both.toml
row one-c-58397 "$i_max_58_a" --params $dir/one-c-58397.toml
row dt-30s "$i_max_a" --dt 30
row dt-60s "$i_max_a" --dt 60
row t0-25C "$i_max_a" --t0-k 298.15
row ambient-27C "$i_max_a" --ambient-k 300.15
row soc-as-stoichiometry "$i_max_a" --soc-target 0.853333
row defect-1-anode-activation "$i_max_a" --params $dir/cathode-anode-diffusivity-and-activation.toml
row ohmic-no-area-only "$i_max_a" --params $dir/ohmic-drop-no-area-only.toml
row heat-x2 "$i_max_a" --heat-factor 2
row r-th-2 "$i_max_a" --params $dir/thermal-resistance-2.toml
row follow-up "$i_max_58_a" --t-max-k 313.15 --params $dir/one-c-58397.toml --dt 30
row follow-up-defects "$i_max_58_a" --t-max-k 313.15 --params $dir/defects-both-one-c-58397.toml --dt 30
row follow-up-stoichiometry "$i_max_58_a" --t-max-k 313.15 --params $dir/one-c-58397.toml --dt 30 --soc-target 0.853333
row follow-up-stoichiometry-heat-x4 "$i_max_58_a" --t-max-k 313.15 --params $dir/one-c-58397.toml --dt 30 --soc-target 0.853333 --heat-factor 4
row heat-x6-40C "$i_max_a" --t-max-k 313.15 --heat-factor 6
row heat-x10 "$i_max_a" --heat-factor 10

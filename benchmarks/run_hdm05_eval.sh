#!/usr/bin/env bash
# The seed's video protocol (ch. 5, Tab. 5.1) on its own data, HDM05, exactly as run (from the
# repo root); results in benchmarks/VIDEO_RESULTS.md ("HDM05: the seed's protocol on its data"):
#
#     nohup bash benchmarks/run_hdm05_eval.sh kb > out/hdm/kb.log 2>&1 &
#     nohup bash benchmarks/run_hdm05_eval.sh actor > out/hdm/actor.log 2>&1 &
#     nohup bash benchmarks/run_hdm05_eval.sh take > out/hdm/take.log 2>&1 &
#     nohup bash benchmarks/run_hdm05_eval.sh hdmonly > out/hdm/hdmonly.log 2>&1 &
#     then: bash benchmarks/run_hdm05_eval.sh actor_el0 & bash benchmarks/run_hdm05_eval.sh take_el0
#     after a change of the pfv preset: bash benchmarks/run_hdm05_eval.sh kb actor_pfv take_pfv hdmonly_pfv
#
# Test takes: actor bd, the first take (001) of each of the 11 classes. Two databases, both of
# everything human in shared/data (the quadruped is skipped by the loader), F5 on the default
# 252 cameras:
#   actor held out: every take of bd out (--exclude hdm05_bd; mm, bk, tr stay in);
#   take held out:  the 11 test takes out, every other bd take of each class stays in.
# Views, a subset of the seed's grid (azimuth 0-5-180 x elevation 0-10-90) cut to the compute
# budget of a 2-core machine at load ~10 (~3 fps per process): noise 0 on azimuth 0, 90, 180 at
# elevation 40 (3 views), noise 2 px on azimuth 90, elevation 40 (1 view). Each run reports pfv
# or ch5 and, from the same retrieval, the naive baseline (the unweighted mean of the K = 256
# neighbours the solve fits). The two variants ran side by side, one per core. Steps are
# skipped when their JSON exists.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=".venv/bin/python"  # not niced: at load ~10 a niced process got ~2% of a core
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
D=../shared/data
OUT=out/hdm
mkdir -p "$OUT"
CLASSES=(depositFloorR elbowToKnee1RepsLelbowStart grabHighR hopBothLegs1hops
    jogLeftCircle4StepsRstart kickLFront1Reps lieDownFloor rotateArmsBothBackward1Reps
    sneak2StepsLStart squat1Reps throwBasketball)
CLIPS=()
for c in "${CLASSES[@]}"; do CLIPS+=("$D/hdm05/HDM_bd_${c}_001_120.amc"); done

step() { # step NAME COMMAND...: run once, log stderr, record the load average around it
    local name=$1
    shift
    if [[ -s "$OUT/$name.json" ]]; then
        echo "skip $name (exists)"
        return
    fi
    echo "== $name | before: $(uptime)"
    local t0=$SECONDS
    "$@" > "$OUT/$name.out" 2> "$OUT/$name.log"
    echo "== $name done in $((SECONDS - t0)) s | after: $(uptime)"
}

kb() { # kb NAME ARGS...: build a knowledge base once (summary JSON beside it)
    local name=$1
    shift
    if [[ -f "out/$name/meta.json" ]]; then
        echo "skip kb $name (exists)"
        return
    fi
    echo "== kb $name | before: $(uptime)"
    local t0=$SECONDS
    $PY -m core kb build --mocap "$D" --out "out/$name" "$@" > "out/$name.json" 2> "out/$name.err"
    echo "== kb $name done in $((SECONDS - t0)) s | after: $(uptime) | $(du -sh "out/$name")"
}

stage_kb() {
    kb kb_hdm_actor_out --exclude 'hdm05_bd'
    kb kb_hdm_take_out --exclude 'HDM_bd_*_001_120.amc'
}

evaluate() { # evaluate VARIANT CONFIG NOISE VIEWS
    local var=$1 cfg=$2 noise=$3 views=$4
    step "${var}_${cfg}_n${noise}" $PY -m core evaluate video --kb "out/kb_hdm_$var" \
        --clips "${CLIPS[@]}" --views "$views" --config "$cfg" --noise "$noise" \
        --json "$OUT/${var}_${cfg}_n${noise}.json" --progress
}
variant() { # variant VARIANT: noise 0 on 3 views for pfv then ch5, then noise 2 on 1 view
    evaluate "$1" pfv 0 az0:180:90,el40
    evaluate "$1" ch5 0 az0:180:90,el40
    evaluate "$1" pfv 2 az90,el40
    evaluate "$1" ch5 2 az90,el40
}
stage_actor() { variant actor_out; }
stage_take() { variant take_out; }
# pfv alone, after a change of the pfv preset (ch5 does not change with it): into out/hdm/pfv/.
pfv_again() {
    local var=$1
    OUT=out/hdm/pfv
    mkdir -p "$OUT"
    evaluate "$var" pfv 0 az0:180:90,el40
    evaluate "$var" pfv 2 az90,el40
    OUT=out/hdm
}
stage_actor_pfv() { pfv_again actor_out; }
stage_take_pfv() { pfv_again take_out; }
# Run after the above, when time was left: noise 0 at elevation 0 (azimuth 0, 90, 180).
el0() {
    local cfg
    for cfg in pfv ch5; do
        step "${1}_${cfg}_n0_el0" $PY -m core evaluate video --kb "out/kb_hdm_$1" \
            --clips "${CLIPS[@]}" --views az0:180:90,el0 --config "$cfg" --noise 0 \
            --json "$OUT/${1}_${cfg}_n0_el0.json" --progress
    done
}
stage_actor_el0() { el0 actor_out; }
stage_take_el0() { el0 take_out; }
# The seed's own setup, for comparison: a knowledge base of HDM05 only, the 11 test takes out.
stage_hdmonly() {
    if [[ ! -f out/kb_hdm_only_take_out/meta.json ]]; then
        $PY -m core kb build --mocap "$D/hdm05" --out out/kb_hdm_only_take_out \
            --exclude 'HDM_bd_*_001_120.amc' > out/kb_hdm_only_take_out.json \
            2> out/kb_hdm_only_take_out.err
    fi
    local cfg
    for cfg in ${HDMONLY_CONFIGS:-pfv ch5}; do
        step "hdmonly_take_out_${cfg}_n0" $PY -m core evaluate video \
            --kb out/kb_hdm_only_take_out --clips "${CLIPS[@]}" --views az0:180:90,el40 \
            --config "$cfg" --noise 0 --json "$OUT/hdmonly_take_out_${cfg}_n0.json" --progress
    done
}

stage_hdmonly_pfv() { mkdir -p out/hdm/pfv && OUT=out/hdm/pfv HDMONLY_CONFIGS=pfv stage_hdmonly; }

stages=("$@")
[[ ${#stages[@]} -eq 0 ]] && stages=(kb actor take)
for s in "${stages[@]}"; do "stage_$s"; done

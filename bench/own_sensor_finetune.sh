#!/usr/bin/env bash
# The fine-tune route on drives of other sensor kinds (issue 29), end to end: each drive synthesised
# (or read from ../shared), its true LiDAR poses written as the user's poses file, then
#   dfgat-recipe recipe=finetune data.scans=... data.poses=... data.drive=NAME
# and the before / after figures printed from the runs' summaries (bench/own_sensor_figures.py).
#   bash bench/own_sensor_finetune.sh                      # every drive below, one after another
#   bash bench/own_sensor_finetune.sh solid_state_indoor   # one of them
#   IMPORT_ONLY=1 bash bench/own_sensor_finetune.sh        # only the drives and their pairs (data/own/*:
#                                                            what bench/campaign_acceptance.py evaluates)
# A killed run resumes where it stopped (the recipe's steps and the evaluations' journals).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
DEV=${DEV:-../shared/data/real/dev}
mkdir -p logs/own_sensor

synthetic() {  # name, data config, sensor, extra dfgat-synth overrides...
    local name=$1 data=$2 sensor=$3
    shift 3
    "$BIN/dfgat-synth" "data=$data" "sensor=$sensor" "data.root=data/drives/$name" birds_eye_png=false "$@"
    "$BIN/python" bench/own_pairs_vs_truth.py "data/drives/$name" --write-poses "logs/own_sensor/$name.poses.txt"
    if [ -n "${IMPORT_ONLY:-}" ]; then  # the recipe's first step alone: the import and the pairs
        "$BIN/dfgat-pairs" data=own "data.drive=$name" protocol=own_finetune \
            "data.scans=data/drives/$name/sequences/00/velodyne" "data.poses=logs/own_sensor/$name.poses.txt" \
            data.pairs=null "hydra.run.dir=logs/own_sensor/$name/pairs"
        return
    fi
    # The generator's poses are exact, so the pairs keep them as they are (protocol own_finetune_truth:
    # no ICP refinement). Refined by ICP, the rosette walk's test pairs moved 0.84 deg (median) away
    # from the truth: ICP on a rosette's petals is biased (bench/own_pairs_vs_truth.py, 2026-12-24).
    "$BIN/dfgat-recipe" recipe=finetune "data.scans=data/drives/$name/sequences/00/velodyne" \
        "data.poses=logs/own_sensor/$name.poses.txt" "data.drive=$name" "runs=logs/own_sensor/$name" \
        "overrides=['protocol.icp.enabled=false','protocol.name=own_finetune_truth']"
}

run() {
    case $1 in
        solid_state_indoor) synthetic solid_state_indoor synthetic_solid_state_indoor solid_state_wide ;;
        rosette_indoor) synthetic rosette_indoor synthetic_rosette_indoor livox_avia ;;
        rosette_drive) synthetic rosette_drive synthetic_rosette_drive livox_avia ;;
        # a sensor the shipped weights already handle: a 64-beam street drive of a town of its own
        hdl64_drive) synthetic hdl64_drive synthetic_os0_drive hdl64 data.generator.frames_per_sequence=150 ;;
        balm_os0_indoor)
            # the shared real indoor drive, its own ground-truth pairs; 23 scans, so val and test get
            # more of the drive than the default 10 / 25 % (4 val and 14 test pairs)
            [ -d "$DEV/balm_os0_indoor" ] || { echo "no $DEV/balm_os0_indoor: skipped"; return; }
            [ -z "${IMPORT_ONLY:-}" ] || return 0  # read from ../shared where it is: nothing to import
            "$BIN/dfgat-recipe" recipe=finetune "data.scans=$DEV/balm_os0_indoor/velodyne" \
                "data.pairs=$DEV/balm_os0_indoor/pairs.jsonl" data.drive=balm_os0_indoor \
                runs=logs/own_sensor/balm_os0_indoor \
                "overrides=['protocol.time_split.train=[0.0,0.55]','protocol.time_split.val=[0.55,0.75]']"
            ;;
        *) echo "unknown drive $1" >&2; exit 2 ;;
    esac
}

DRIVES=("$@")
[ ${#DRIVES[@]} -gt 0 ] || DRIVES=(solid_state_indoor rosette_indoor balm_os0_indoor hdl64_drive rosette_drive)
for drive in "${DRIVES[@]}"; do
    echo "=== $drive ($(date -u +%H:%M:%S))"
    run "$drive"
done
[ -n "${IMPORT_ONLY:-}" ] || "$BIN/python" bench/own_sensor_figures.py logs/own_sensor

#!/usr/bin/env bash
# Wrong one-line changes that once passed every relevant test, applied one at a time (and undone):
# each must make the test file given with it fail (its module's own test file, for the changes of
# issue 34). Prints one line per change, then "N of N caught"; exits 1 when a change survives.
#   bash bench/wrong_changes.sh            # every change
#   bash bench/wrong_changes.sh content    # the changes whose description or file holds "content"
set -u
cd "$(dirname "$0")/.."
only=${1:-}
total=0
caught=0
pending=()  # the change applied now (file, text, wrong text), undone on any exit

# Replace the first `from` in `file` with `to`. Applying asserts that `from` is there and `to` is not,
# so that the undo (the same replacement backwards) finds this change alone: the file is not copied
# back, and another edit made to it meanwhile is kept.
replace() {  # file, from, to
  python3 -c '
import pathlib, sys
path, old, new = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
text = path.read_text()
if old not in text:
    sys.exit(f"{path}: the text {old!r} is not there")
path.write_text(text.replace(old, new, 1))
' "$1" "$2" "$3"
}

undo() {
  if [ ${#pending[@]} -eq 3 ]; then
    replace "${pending[0]}" "${pending[2]}" "${pending[1]}" || echo "warning: ${pending[0]} not restored" >&2
    pending=()
  fi
}
trap undo EXIT
trap 'undo; exit 130' INT TERM

try() {  # file, text, wrong text, test files, what the change does
  case "$1 $5" in *"$only"*) ;; *) return ;; esac
  total=$((total + 1))
  if grep -qF -- "$3" "$1"; then
    echo "$5: the wrong text is already in $1 (the undo could not tell them apart)"
    return
  fi
  replace "$1" "$2" "$3" || { echo "$5: not applied"; return; }
  pending=("$1" "$2" "$3")
  out=$(timeout 900 .venv/bin/python -m pytest -q -p no:cacheprovider $4 2>&1)
  status=$?
  undo
  # caught: pytest ran and tests failed (1); 0 is a change that survived, anything else did not run
  verdict="SURVIVED"
  if [ $status -eq 1 ]; then
    caught=$((caught + 1))
    verdict="caught"
  elif [ $status -ne 0 ]; then
    verdict="NOT RUN (pytest exit $status)"
  fi
  echo "$5: $verdict by $4 ($(echo "$out" | tail -1))"
}

try src/dfgat/losses/descriptor.py "(self.negative_margin - distances)" "(self.positive_margin - distances)" "tests/losses/test_descriptor.py" "circle negative margin -> positive"
try src/dfgat/eval/pairs.py "yaw_range_deg=180.0" "yaw_range_deg=160.0" "tests/eval/test_runner.py" "headings +/-160"
try src/dfgat/files/settings.py "set(stored) | set(requested)" "set(stored) & set(requested)" "tests/files" "journal key over the intersection"
try src/dfgat/files/atomic.py "            os.replace(temporary, path)" "            __import__('shutil').copyfile(temporary, path)" "tests/files" "atomic rename -> plain copy"
# issue 34, item 6: the ten that every mirror test file let through
try src/dfgat/data/recordings.py "finite = np.isfinite(xyz).all(axis=1)" "finite = np.isfinite(xyz).any(axis=1)" \
  "tests/data/test_recordings.py" "a recorded point with one coordinate missing kept"
try src/dfgat/pipelines/drive_odometry.py "poses[index] = poses[edge.target] @ edge.transformation" \
  "poses[index] = edge.transformation @ poses[edge.target]" \
  "tests/pipelines/test_drive_odometry.py" "drive poses chained in the wrong order"
try src/dfgat/pipelines/drive_odometry.py "return disagreement[0] > metres or disagreement[1] > degrees" \
  "return disagreement[0] > metres and disagreement[1] > degrees" \
  "tests/pipelines/test_drive_odometry.py" "a skip edge disagrees only in metres and degrees at once"
try src/dfgat/eval/pairs.py "        digest.update(pair.transform.round(9).tobytes())" \
  "        pass  # the transforms left out" \
  "tests/eval/test_pairs.py" "evaluation fingerprint without the ground-truth transforms"
try src/dfgat/geometry/solvers.py \
  "pairs = np.stack([len(src_cloud) + np.arange(count), len(ref_cloud) + np.arange(count)], axis=1)" \
  "pairs = np.stack([len(ref_cloud) + np.arange(count), len(src_cloud) + np.arange(count)], axis=1)" \
  "tests/geometry/test_solvers.py" "RANSAC candidate offsets with the cloud lengths swapped"
try src/dfgat/geometry/dense_matching.py \
  "chosen = chosen[np.linspace(0, len(chosen) - 1, count).round().astype(np.int64)]" "chosen = chosen[:count]" \
  "tests/geometry/test_dense_matching.py" "voxel sample thinned to the first cells"
try src/dfgat/checkpoints.py "not math.isfinite(value):" "math.isnan(value):" \
  "tests/test_checkpoints.py" "an infinite checkpoint number accepted"
try src/dfgat/files/content_hash.py "if entry is not None and entry[:2] == [status.st_size, status.st_mtime_ns]:" \
  "if entry is not None and entry[0] == status.st_size:" \
  "tests/files/test_content_hash.py" "content hash cache keyed by size alone"
try src/dfgat/files/content_hash.py "if time.time() - status.st_mtime_ns / 1e9 > RACY_SECONDS:" \
  "if time.time() - status.st_mtime_ns / 1e9 < RACY_SECONDS:" \
  "tests/files/test_content_hash.py" "racily clean digests cached, settled ones not"
try src/dfgat/checkpoints.py "unexpected = [name for name in state if name not in expected]" \
  "unexpected: list[str] = []" \
  "tests/test_checkpoints.py" "a state_dict with parameters the model lacks accepted"

echo "$caught of $total caught"
[ "$caught" -eq "$total" ]

#!/usr/bin/env bash
# Each of the four wrong one-line changes that once passed every relevant test, applied one at a time
# (and undone): each must make at least one test fail. Prints one line per change.
#   bash bench/wrong_changes.sh
set -u
cd "$(dirname "$0")/.."
backup=$(mktemp)
try() {  # file, python replacement, tests
  cp "$1" "$backup"
  python3 -c "import sys,pathlib; p=pathlib.Path(sys.argv[1]); s=p.read_text(); a,b=sys.argv[2],sys.argv[3]; assert a in s, a; p.write_text(s.replace(a,b,1))" "$1" "$2" "$3"
  out=$(timeout 900 .venv/bin/python -m pytest -q -p no:cacheprovider $4 2>&1 | tail -1)
  cp "$backup" "$1"
  echo "$5: $out"
}
try src/dfgat/losses/descriptor.py "(self.negative_margin - distances)" "(self.positive_margin - distances)" "tests/losses/test_descriptor.py" "circle negative margin -> positive"
try src/dfgat/eval/runner.py "yaw_range_deg=180.0" "yaw_range_deg=160.0" "tests/eval/test_runner.py" "headings +/-160"
try src/dfgat/files/settings.py "set(stored) | set(requested)" "set(stored) & set(requested)" "tests/files" "journal key over the intersection"
try src/dfgat/files/atomic.py "            os.replace(temporary, path)" "            __import__('shutil').copyfile(temporary, path)" "tests/files" "atomic rename -> plain copy"

# Shared by scripts/train_weights.sh and scripts/demo.sh (sourced).
# train_once <run folder> <command...>: run a training entry point into <run folder> unless it
# finished before (marker <run folder>/done); a killed run resumes from its last.ckpt.
train_once() {
  local folder=$1; shift
  [ -f "$folder/done" ] && return 0
  local resume=""
  [ -f "$folder/checkpoints/last.ckpt" ] && resume="ckpt_path=$folder/checkpoints/last.ckpt"
  "$@" hydra.run.dir="$folder" callbacks.progress_bar=null $resume
  touch "$folder/done"
}

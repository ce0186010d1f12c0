# @package _global_
# make demo: the synthetic test drives (sequences 08-10), their pairs with ICP-refined ground truth,
# and dfgat-eval with the shipped weights against FPFH + RANSAC and the other rows, with its report.
name: demo
runs: logs/demo
steps:
  synth:
    title: synthesise the test drives (sequences 08-10)
    stage: synthesise
    overrides: [data=synthetic_demo, "data.sequences=[8,9,10]"]
  pairs:
    title: test pairs with ICP-refined ground truth
    stage: pairs
    overrides: [data=synthetic_demo, "splits=[test]"]
  eval:
    title: evaluate with the shipped weights (keypoints extracted on the fly)
    stage: evaluate
    # a run with other settings (say, of an older dfgat) is moved into eval/previous-<time>/
    overrides: [data=synthetic_demo, "torch_threads=${torch_threads}", other_settings=set_aside]
done_message: "report: ${runs}/eval/report/report.html (also report.md and the per-pair CSV in ${runs}/eval)"

# @package _global_
# Table 1 (matching) and the registration figures of a weights bundle (default: the shipped one) on
# synthetic_demo: the paper's protocol (MDGAT's pairs, one random partner within 0-11 m per frame of
# sequence 10; ground-truth rule mdgat with its 10 % positive-share filter), the mutual rule on the
# same pairs, and the standard test split (sequences 08-10, mutual rule, registration success / RTE /
# RRE of DFGAT without ICP). About 8 minutes on 2 CPU cores; a finished evaluation is reused.
#   dfgat-recipe recipe=bench_table1 [weights=logs/candidate.pt runs=logs/table1_candidate]
name: bench_table1
runs: logs/table1
weights: null   # a bundle; null = the shipped one
steps:
  synth:
    stage: synthesise
    overrides: [data=synthetic_demo, "data.sequences=[8,9,10]"]
  pairs:
    stage: pairs
    overrides: [data=synthetic_demo, protocol=mdgat, "splits=[test]"]
  pairs_standard:
    stage: pairs
    overrides: [data=synthetic_demo, protocol=standard, "splits=[test]"]
  eval_mdgat:
    title: MDGAT's pairs, ground truth mdgat
    stage: evaluate
    overrides: [data=synthetic_demo, protocol=mdgat, ground_truth=mdgat, "methods=[dfgat]", "torch_threads=${torch_threads}", "weights=${weights}"]
  eval_mutual:
    title: MDGAT's pairs, ground truth mutual
    stage: evaluate
    overrides: [data=synthetic_demo, protocol=mdgat, ground_truth=mutual, "methods=[dfgat]", "torch_threads=${torch_threads}", "weights=${weights}"]
  eval_standard:
    title: the standard test split
    stage: evaluate
    overrides: [data=synthetic_demo, protocol=standard, "methods=[dfgat]", "torch_threads=${torch_threads}", "weights=${weights}"]
  report:
    title: Tables 1-3 of the three evaluations
    stage: report
    of: ${runs}
    heading: Table 1 protocols
done_message: "report: ${runs}/report/report.md"

# The project's targets for the learned methods (issue 6), checked by
#   bevloc eval DATA_DIR --out OUT --targets tools/eval_targets.yaml
# Each: label (free text, shown in results.json/results.md), metric (bevloc.eval.aggregate.Target
# says how it is read), op (<=, >= or in) and bound (a number; [lo, hi] for "in").
targets:
  - {label: "recall@1 / classical recall@1 >= 3", metric: "recall@1/classical", op: ">=", bound: 3.0}
  - {label: "recall@10 >= 0.9", metric: "recall@10", op: ">=", bound: 0.9}
  - {label: "APE (GPS first only) / odometry APE <= 0.2", metric: "ape_first/odometry", op: "<=", bound: 0.2}
  - {label: "fine RMSE <= 3 m", metric: "fine_rmse_m", op: "<=", bound: 3.0}
  - {label: "NEES mean in [1, 4]", metric: "nees_fused_mean", op: "in", bound: [1.0, 4.0]}
  - {label: "NEES share inside the 95 % bound >= 0.9", metric: "nees_fused_inside_95", op: ">=", bound: 0.9}

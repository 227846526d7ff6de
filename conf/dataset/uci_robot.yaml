# UCI Robot Execution Failures: wrist force/torque (6 channels x 15 steps, 315 ms) after a
# failure, 463 series in 5 learning problems (LP1 approach to grasp, LP2 transfer of a part,
# LP3 position of the part after a transfer failure, LP4 approach to ungrasp, LP5 motion with
# the part). "normal" (LP3: "ok") is the nominal class; with several problems the failure
# classes are named "lpX/<failure>". No published split: stratified, seeded (docs/data.md).
# Files: `python -m src.data.download uci_robot` puts lp1.data ... lp5.data in data/uci_robot/.
name: uci_robot
root: data/uci_robot
problems: [lp1, lp2, lp3, lp4, lp5]   # any subset, e.g. dataset.problems=[lp1]
loader:
  _target_: src.data.uci_robot.load_uci_robot
  _partial_: true
  root: ${..root}
  problems: ${..problems}
  test_fraction: 0.3
  split_seed: 0
batch_size: 16
eval_batch_size: 512
standardise: true
eval:
  nominal_class: normal
  classify: true
  cv10: false

format: omnical-datasets/1
notes: Synthetic OMR IV logs (ROS 2 MCAP) of one true robot, drawn by the first run's seed. Each command
  is run inside datasets/; the same command and seed give the same bytes with the pinned versions of constraints.txt.
  Remake and compare with `python -m sim.datasets`.
runs:
- name: omr4_a_exciting
  role: calibration
  description: exciting motion (random multisine in vx, vy, omega), 60 s; draws the true robot
  command: omnical simulate --robot omr4 --trajectory exciting --duration 60 --seed 1 --slip 0.01 -o omr4_a_exciting.mcap
  seed: 1
  truth: omr4_a_exciting.truth.yaml
  files:
  - path: omr4_a_exciting.mcap
    bytes: 625698
    sha256: c569b6e38652586f9bc78dca1c04199089f07b80b18c8ac8e940d54fa24ed90a
  - path: omr4_a_exciting.truth.yaml
    bytes: 802
    sha256: 0eb0849d627168ba19a54da5766360dec0dfc27396fcb172d75a8a73d2361a71
- name: omr4_b_exciting
  role: calibration
  description: another exciting motion, 45 s, same robot
  command: omnical simulate --robot omr4 --truth omr4_a_exciting.truth.yaml --trajectory exciting --duration
    45 --seed 2 --slip 0.01 -o omr4_b_exciting.mcap
  seed: 2
  truth: omr4_a_exciting.truth.yaml
  files:
  - path: omr4_b_exciting.mcap
    bytes: 471072
    sha256: baa316c524b08fd03a7db8ceaa73f0192f892715576a368321038738a4faad0c
- name: omr4_c_circle
  role: calibration
  description: a 1 m circle at 0.3 m/s, 30 s, same robot
  command: omnical simulate --robot omr4 --truth omr4_a_exciting.truth.yaml --trajectory circle --duration
    30 --seed 3 --slip 0.01 -o omr4_c_circle.mcap
  seed: 3
  truth: omr4_a_exciting.truth.yaml
  files:
  - path: omr4_c_circle.mcap
    bytes: 311694
    sha256: 791601fe51339de81014bd9dc6185d274b7aa8516a91f02901ab36c6d907a9c0
- name: omr4_d_umbmark
  role: held-out
  description: UMBmark squares (1 m, both directions), 60 s, with a 200 Hz yaw gyro; held out for evaluation
    and the odometry filter
  command: omnical simulate --robot omr4 --truth omr4_a_exciting.truth.yaml --trajectory umbmark --duration
    60 --seed 4 --slip 0.01 --gyro -o omr4_d_umbmark.mcap
  seed: 4
  truth: omr4_a_exciting.truth.yaml
  files:
  - path: omr4_d_umbmark.mcap
    bytes: 1000937
    sha256: 20b2d1a59e4684a7f67741f6830f7864373fa3e0bf272b58274b0d3f46e0e5e2

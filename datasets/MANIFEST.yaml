format: omnical-datasets/1
notes: Synthetic OMR IV logs (ROS 2 MCAP) of one true robot, drawn by the first run's seed. Each command
  is run inside datasets/; the same command and seed give the same bytes with the pinned versions of constraints.txt.
  Remake and compare with `python -m sim.datasets`. The real entries are copies of real data, never remade;
  --check checks them too.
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
real:
- name: optiodom-omni3
  folder: optiodom-omni3
  description: 'Real robot: two sessions (square/221220201934, 11 runs, calibration; joystick/221220202228,
    4 runs, held out) of the OptiOdom omni3 sample, encoder increments at 25 Hz with OptiTrack ground
    truth; copied byte for byte from ../shared/datasets/optiodom-omni3/ (tests/test_demo.py compares them).
    Its README.md is omnical''s attribution.'
  source: Sousa, Petry, Costa, Moreira, OptiOdom, J. Intell. Robot. Syst. 105:39 (2022), doi 10.1007/s10846-022-01630-3;
    github.com/sousarbarb/optiodom
  licence: MIT (optiodom-omni3/LICENSE)
  files:
  - path: optiodom-omni3/LICENSE
    bytes: 1116
    sha256: c44974c331cc714034eed6a43e8875cea92232183e14fb94ca36c06ee8a28fe6
  - path: optiodom-omni3/README.md
    bytes: 2339
    sha256: 687ea75e6c4b9051a50ac2207c0d4c1c47db4fb3ec2024f3057103429badbf66
  - path: optiodom-omni3/joystick/221220202228/221220202228_metadata.csv
    bytes: 224
    sha256: 7f6478febc3fd3c05c8f8dd3f9310ec3bc776507dc442b2c9d75c05c9f0d0a74
  - path: optiodom-omni3/joystick/221220202228/221220202228_run-01.csv
    bytes: 168436
    sha256: 0cf30d4e7e68f1dfb04ae88aada511cd79c261c0abc5ec467be69c5540136230
  - path: optiodom-omni3/joystick/221220202228/221220202228_run-02.csv
    bytes: 141634
    sha256: c952096cf95e082e8c55c1977c3bc603ffa81b727e5ccb9e07bae84819b1bf60
  - path: optiodom-omni3/joystick/221220202228/221220202228_run-03.csv
    bytes: 163624
    sha256: 17ca0a6a7fd3f58a830dfd5ba2e8b455aa9da3e1eab7a3b1dd90905ff0cf0176
  - path: optiodom-omni3/joystick/221220202228/221220202228_run-04.csv
    bytes: 149800
    sha256: 54213be0a492821b65aa7f0820ace831cad44d0c195085c33d696d6d55008c94
  - path: optiodom-omni3/square/221220201934/221220201934_metadata.csv
    bytes: 461
    sha256: 8c1c70f6bc85e68f8b924c544375316055ba1d5c49309883638e5b93fc1121bc
  - path: optiodom-omni3/square/221220201934/221220201934_run-01.csv
    bytes: 106344
    sha256: debc40110a50b2e73cfc11109cb7c864d23cfe17dc65705948227811a1e06ae6
  - path: optiodom-omni3/square/221220201934/221220201934_run-02.csv
    bytes: 108185
    sha256: e618dc8ca96860a09b86ef610f2996bfe6b11ae26859477c1e4c0d07020f73bd
  - path: optiodom-omni3/square/221220201934/221220201934_run-03.csv
    bytes: 106463
    sha256: f28a006fdc7ef7b01160e628c4c58c06255afcf62688272d4a40e2e31134555c
  - path: optiodom-omni3/square/221220201934/221220201934_run-04.csv
    bytes: 105209
    sha256: d340e8c9f1ebf41bcc973178894d5f26743361cd711a44eadb8b66ceed412042
  - path: optiodom-omni3/square/221220201934/221220201934_run-05.csv
    bytes: 105578
    sha256: 600693f6879cfb148c90670697b7c8db426591ebd9376681f08f62daf754652d
  - path: optiodom-omni3/square/221220201934/221220201934_run-06.csv
    bytes: 105696
    sha256: cf44cb7f2e636a3cd18015f7680d4120f1bd3a6300ab632e80ffd57f0d624146
  - path: optiodom-omni3/square/221220201934/221220201934_run-07.csv
    bytes: 109073
    sha256: 0d91d7eb554ca0a109765f936ce28daec129d649f239b67d5730b45500f34618
  - path: optiodom-omni3/square/221220201934/221220201934_run-08.csv
    bytes: 106700
    sha256: 6dd3e39e0ebdf9311c71d7baa1aa9dc1a166826b169f7f38dc3cc358b3ba1e98
  - path: optiodom-omni3/square/221220201934/221220201934_run-09.csv
    bytes: 107556
    sha256: 7dbcdb82add9fc3ebe88c5bef1cc5eb32d3fcb7b7cfc8fadeec454023cd710f1
  - path: optiodom-omni3/square/221220201934/221220201934_run-10.csv
    bytes: 94907
    sha256: 3564b6ea9162f83ecdcd347e554f53156b0cefa6b1f92ee073309c0c47f7207a
  - path: optiodom-omni3/square/221220201934/221220201934_run-11.csv
    bytes: 95481
    sha256: 3ce5883976cba5b580da792ae64388f7c72409960d392e7e3272b099b80e6687

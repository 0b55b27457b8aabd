# SYNTHETIC RECORDING — not real-world data.
# Written by `xfer record` from the SUMO task `left` (seed 2), with sensor noise,
# track dropouts and position jitter; the labels come from the noise-free tracks.
tracks: test.csv
synthetic: true
source: 'SYNTHETIC: xfer record from the SUMO task `left`, seed 2, 60 s at 100 ms frames; position jitter 0.15 m, speed noise 0.3 m/s, heading noise 0.03 rad, dropouts 0.01 per frame lasting 4 frames on average; labels from the noise-free tracks'
stop_line: { x: 1.6, y: -7.2, psi_rad: 1.570796 }
ego_path: [[1.6, -7.2], [1.6, -7.2], [1.25, -3.35], [0.2, -0.6], [-1.55, 1.05], [-4, 1.6], [-4, 1.6], [-40, 1.6]]
conflict_zone: [[0, 7.2], [3.2, 7.2], [3.64, 4.98], [4.2, 4.2], [4.98, 3.64], [5.98, 3.31], [7.2, 3.2], [7.2, -3.2], [4.98, -3.64], [4.2, -4.2], [3.64, -4.98], [3.31, -5.98], [3.2, -7.2], [0, -7.2], [-0.44, -4.98], [-1, -4.2], [-1.78, -3.64], [-2.78, -3.31], [-4, -3.2], [-4, 3.2], [-1.78, 3.64], [-1, 4.2], [-0.44, 4.98], [-0.11, 5.98], [0, 7.2]]
bounds: { x: [-130, 130], y: [-28, 22] }
turn_speed: 7.33
lanes:
  - [[-110, -1.6], [-4, -1.6], [-4, -1.6], [7.2, -1.6], [7.2, -1.6], [40, -1.6]]
  - [[110, 1.6], [7.2, 1.6], [7.2, 1.6], [-4, 1.6], [-4, 1.6], [-40, 1.6]]
labels: [[500, 2000], [4600, 5800], [7800, 9900], [11600, 12700], [14200, 14700], [16400, 17400], [18800, 20000], [21400, 24100], [25500, 25700], [27600, 28400], [30700, 31100], [32700, 35800], [37300, 37700], [39900, 40900], [42300, 43100], [44800, 47800], [49200, 52000]]

# The paper's scale claim ("to the order of a million nodes"), a step of it: 100 000 houses,
# 20x the headline, at the headline's density (5000 houses a km^2, section 3.1) on 20 km^2,
# in 180 clusters of the paper's size (about 556 houses; Fig. Dis: 5000 in 9) under degree-6
# controllers: L = ceil(log_6 180) + 1 = 4 layers (180 -> 30 -> 5 -> 1). Houses are numbered
# per PAN (more than the 57 343 short addresses of one plan: devices/addresses.py).
# The frame log and the per-house table are off: 20 million rows each for the hour, which the
# collation would hold in memory (docs/scale.md); the power table and the summary stay.
houses:
  count: 100000
area:
  width_m: 4472.136
  height_m: 4472.136
topology:
  kind: distributed
  clusters: 180
  degree: 6
output:
  frames: false
  houses: false

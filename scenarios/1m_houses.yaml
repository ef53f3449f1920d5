# The paper's scale claim, "to the order of a million nodes": 1 000 000 houses at the
# headline's density (5000 a km^2, section 3.1) on 200 km^2, in 1800 clusters of the paper's
# size (about 556 houses) under degree-43 controllers: L = ceil(log_43 1800) + 1 = 3 layers
# (1800 -> 42 -> 1). A deeper tree would put more than 65 535 houses under a child of the top,
# more than an aggregate report's 16-bit house count carries (devices/messages.py). Houses are
# numbered per PAN (devices/addresses.py). One emulated minute: docs/scale.md.
duration_s: 60
houses:
  count: 1000000
area:
  width_m: 14142.136
  height_m: 14142.136
topology:
  kind: distributed
  clusters: 1800
  degree: 43
output:
  frames: false
  houses: false

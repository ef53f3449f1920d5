# The headline with a constant jammer in the middle cluster (4), 100 m from its controller:
# 250 mW (the network's own power) on the cluster's channel, half the time, in 5 ms bursts,
# from 300 s to 2100 s. The other clusters' channels are orthogonal: only cluster 4 suffers
# (docs/security.md).
houses:
  count: 5000
topology:
  kind: distributed
  clusters: 9
attackers:
  - kind: jammer
    cluster: 4
    mode: constant
    power_mw: 250
    duty_cycle: 0.5
    burst_s: 0.005
    start_s: 300
    stop_s: 2100

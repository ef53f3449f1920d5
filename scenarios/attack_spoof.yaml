# The headline (5000 houses, 9 clusters, one hour) with a spoofer in the middle cluster (4):
# from 300 s on it forges a "release every load" command for each of the cluster's 556 houses
# in the house's downlink slot, from the controller's address, every control period.
# No frame security: the gateways obey it, and the replays (docs/security.md).
houses:
  count: 5000
topology:
  kind: distributed
  clusters: 9
attackers:
  - kind: spoofer
    cluster: 4
    action: release
    start_s: 300
  # ... and a replayer in cluster 0 that records the controller's commands from 300 s to
  # 900 s and sends each again 10 control periods later, in the same slot.
  - kind: replayer
    cluster: 0
    start_s: 300
    record_until_s: 900
    delay_periods: 10

# The headline with the whole PLC backbone down for five minutes, from 1200 s to 1500 s: no
# limits down, no reports up. Each cluster keeps its last limit for parent_timeout_periods,
# then takes its safe share (docs/faults.md).
houses:
  count: 5000
topology:
  kind: distributed
  clusters: 9
faults:
  - kind: backbone_outage
    at_s: 1200
    duration_s: 300
    clusters: all

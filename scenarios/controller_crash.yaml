# The headline with the middle cluster's controller (4) crashing at 1200 s and restarting two
# minutes later, knowing nothing: it rebuilds its picture from the houses' next reports.
# The gateways give their loads back once they have heard no command for three control
# periods (houses.fallback: release; with the default `keep` they would hold their last
# command, and a two-minute crash would not show at all: docs/faults.md).
houses:
  count: 5000
  fallback: release
topology:
  kind: distributed
  clusters: 9
faults:
  - kind: controller_crash
    controller: controller/4
    at_s: 1200
    duration_s: 120

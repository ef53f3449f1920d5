# scenarios/attack_spoof.yaml with IEEE 802.15.4 frame security, MIC-32 (key identifier mode 1):
# the spoofer forges the same commands, secured at the network's level with a key of its own,
# and every one fails its MIC at the gateways (docs/security.md). The key file is a demo key:
# run from the repository root (paths are relative to the working directory).
houses:
  count: 5000
topology:
  kind: distributed
  clusters: 9
security:
  level: mic-32
  key_id_mode: 1
  key_file: scenarios/keys/demo.key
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

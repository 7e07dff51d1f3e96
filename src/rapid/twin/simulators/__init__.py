"""Device simulators: servers on loopback that speak the real devices' wire protocols.

- `gantry_server.GantrySimServer`: the gantry controller (docs/protocols/gantry.md).
- `nutrunner_server.NutRunnerSimServer`: the nut-runner tool board (docs/protocols/nutrunner.md),
  its current from `motor_model` with a pluggable `fastener_load`.
- `faults.FaultPlan`: faults to inject (dropped connection, delayed reply, malformed frame,
  stalled motor, encoder fault).
"""

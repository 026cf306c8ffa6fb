"""``follow sim``: the whole closed loop against the simulated world, every service its own
OS process over Zenoh on loopback.

- run.py: the hub, the services, the walk (``simulate``, ``SimOptions``);
- run_files.py: the camera file, template and config the services read;
- recorder.py: what crosses the bus, as samples (follow/sim_records.py);
- faults.py: ``--inject`` faults, the garbage payloads, each fault's report.

The summary itself is pure, in follow/sim_metrics.py.
"""
from follow.simulation.faults import GARBAGE_TARGETS, SERVICES, Fault, garbage_payloads
from follow.simulation.run import SimError, SimOptions, simulate

__all__ = ["Fault", "GARBAGE_TARGETS", "SERVICES", "SimError", "SimOptions", "garbage_payloads", "simulate"]

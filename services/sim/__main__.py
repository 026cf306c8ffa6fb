"""``python -m services.sim``: the simulated world (see services/sim/service.py)."""
from services.sim.service import add_arguments, main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("sim", main, add_arguments))

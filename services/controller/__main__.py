"""``python -m services.controller``: the controller service (see services/controller/service.py)."""
from services.controller.service import main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("controller", main))

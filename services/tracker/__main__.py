"""``python -m services.tracker``: the tracker service (see services/tracker/service.py)."""
from services.tracker.service import main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("tracker", main))

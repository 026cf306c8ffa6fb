"""``python -m services.hardware [--config FILE] [--set hardware.pioneer_port=...]``."""
from services.hardware.service import main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("hardware", main))

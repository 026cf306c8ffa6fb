"""``python -m services.capture``: the capture service (see services/capture/service.py)."""
from services.capture.service import add_arguments, main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("capture", main, add_arguments))

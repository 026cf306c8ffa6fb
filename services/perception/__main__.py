"""``python -m services.perception [--config FILE] [--set perception.template=FILE] ...``."""
from services.perception.service import main
from shared.runner import run_service

if __name__ == "__main__":
    raise SystemExit(run_service("perception", main))

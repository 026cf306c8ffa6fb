"""experiments/stress.py through `follow bench stress`: a real degraded clip scored against
plain SIFT, the table's shape, and refusals. Needs ../shared/data/pot-V25_2 (fails without it)."""
import json
from pathlib import Path

from experiments.stress import markdown

REPO = Path(__file__).resolve().parents[2]
POT = REPO.parent / "shared" / "data" / "pot-V25_2"


def test_the_default_pipeline_tracks_the_target_at_a_third_of_its_size(follow_cli):
    """pot-V25_2 with every frame at a third of its size (427x240, the target about 95x125 px
    against a 282x379 template). Measured at commit 89e9f7c: default 100 % within 5 px, median
    1.38 px; plain SIFT 100 %, 0.68 px. Both must stay at 100 %; the medians may not exceed 2 px."""
    assert POT.is_dir(), f"the real clip is missing: {POT} (../shared/data/pot-V25_2 next to the repo)"
    done = follow_cli("bench", "stress", "--dataset", str(POT), "--only", "scale 1/3", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    (row,) = report["rows"]
    assert row["frame_px"] == [427, 240] and row["scored"] == 25 and row["frames"] == 50
    assert row["pipeline"]["precision"] == 1.0 and row["plain"]["precision"] == 1.0, row
    assert row["pipeline"]["median_error_px"] < 2.0 and row["plain"]["median_error_px"] < 2.0, row
    table = markdown(report).splitlines()
    assert len(table) == 3 and table[2].startswith("| scale 1/3 | 25 | 100 % |")


def test_unknown_degradations_and_datasets_are_refused_in_one_line(follow_cli, tmp_path):
    for args, message in ((["--only", "fog"], "unknown degradation 'fog'"), (["--dataset", str(tmp_path)], "not a POT sequence")):
        refused = follow_cli("bench", "stress", *args)
        assert refused.returncode == 2 and message in refused.stderr and len(refused.stderr.strip().splitlines()) == 1, refused.stderr

"""Recognition on the Oxford graf sequence (viewpoint 20-60 deg)."""
import pytest

from experiments.recognition import evaluate, load_dataset


@pytest.fixture
def graf(graf_dir):
    return load_dataset(graf_dir)


def test_sift_recovers_pairs_2_to_4(graf):
    template, pairs = graf
    result = evaluate("sift", template, [p for p in pairs if p[0] <= 4])
    for row in result["pairs"]:
        assert row["detected"] and row["corner_error_px"] < 4.0, row
        assert row["feature_corner_error_px"] < 4.0, row  # features alone, before ECC
    assert result["recognition_rate"] == 1.0


def test_asift_enrolment_recovers_all_five_pairs(graf):
    template, pairs = graf
    rows = evaluate("asift", template, pairs)["pairs"]
    assert [row["pair"] for row in rows] == ["1-2", "1-3", "1-4", "1-5", "1-6"]
    for row in rows:
        assert row["detected"] and row["corner_error_px"] < 4.0, row
        # without the refinement the features alone still place every pair within a few pixels
        assert row["feature_corner_error_px"] < 6.0, row


def test_cold_klt_only_handles_the_small_viewpoint_change(graf):
    template, pairs = graf
    rows = evaluate("klt", template, pairs)["pairs"]
    assert rows[0]["detected"] and rows[0]["corner_error_px"] < 4.0
    assert not rows[-1]["recognised"]

"""Files that are not recordings get a reason (issue 18.7: an empty MCAP said "not an MCAP
file: " and nothing more), through the commands users run."""
import pytest

from shared import recording


@pytest.mark.parametrize("content, reason", [
    (b"", "it is empty (0 bytes)"),
    (b"hello, not a recording", "it does not start with the MCAP magic bytes (starts with b'hello, n')"),
])
def test_not_an_mcap_file_says_why(tmp_path, follow_cli, content, reason):
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    with pytest.raises(recording.RecordingError) as error:
        recording.info(path)
    assert str(error.value) == f"{path}: not an MCAP file: {reason}"
    with pytest.raises(recording.RecordingError, match="not an MCAP file: it"):
        list(recording.read(path))
    proc = follow_cli("replay", str(path))
    assert proc.returncode == 2 and proc.stderr.strip() == f"follow replay: error: {path}: not an MCAP file: {reason}"


def test_a_file_cut_after_its_magic_says_so(tmp_path):
    path = tmp_path / "cut.mcap"
    path.write_bytes(recording.MCAP_MAGIC)  # the magic and nothing after it
    with pytest.raises(recording.RecordingError) as error:
        list(recording.read(path))
    text = str(error.value)
    assert text == f"{path}: not an MCAP file: it ends in the middle of a record (cut short)"

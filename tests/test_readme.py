"""The README is the user's map: it must name every key and both commands."""

from pathlib import Path

from schemas.keys import ALL_KEYS

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_lists_every_key_with_its_message():
    for key in ALL_KEYS:
        suffix = key.suffix.replace("*", "<service>")
        row = next((line for line in README.splitlines() if line.startswith(f"| `dlo/<rig>/{suffix}`")), None)
        assert row is not None, f"README misses key {suffix}"
        assert f"`{key.message.__name__}`" in row


def test_readme_gives_the_two_commands():
    assert "make demo" in README and "make test" in README

"""The MCAP recorder: `dlo record` writes everything on dlo/** into MCAP files; see records.py for the
channel layout (valid messages on their key, invalid payloads on invalid/<key>) and reader.py to read back."""

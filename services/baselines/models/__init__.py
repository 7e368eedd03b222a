"""The shipped SAC policies (package data); see README.md here."""

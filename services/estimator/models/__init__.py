"""The shipped RBFN checkpoints (package data); see README.md here."""

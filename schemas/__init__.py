"""Message models, key expressions and task definitions shared by every dlo service."""

from schemas import keys, messages, tasks
from schemas.messages import ALL_MESSAGES

__all__ = ["keys", "messages", "tasks", "ALL_MESSAGES"]

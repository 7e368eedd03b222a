"""Who may do what on a secured bus: the roles and the router's access-control list (pure, no I/O).

The rights come from the one table of keys (schemas/keys.py: who writes each key, serves or asks each
queryable), not spelled out again. The router checks what each authenticated client sends it (ingress): a role
may put the keys it writes, serve and query its queryables, put its own health (health/<role>) and hold its own
liveliness token (alive/<role>). Every role may subscribe and receive (egress), but only what the ingress rules let
through exists to be received. Keys are patterns over every rig (dlo/*/…), except for the operators added by
name, whose rights (reading included) may be limited to some rigs (dlo/<rig>/…).

Zenoh's advanced publisher and subscriber (history, recovery, detection: services/bus/typed.py) talk on
<key>/@adv/…, which `dlo/**` does not match: a writer of a key also gets its <key>/@adv/pub/** (cache queryable,
heartbeat, detection token) and may reply on the key itself (the cache answers with the samples); every role may
query <…>/@adv/** (history and recovery) and hold subscriber-detection tokens under <…>/@adv/sub/**.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.keys import ALIVE, ALL_KEYS, CLIENTS, SERVICES

READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "liveliness_query", "declare_liveliness_subscriber")
EVERYTHING = "dlo/**"
ADVANCED = "dlo/**/@adv/**"
"""What the advanced publishers and subscribers of every key use; `dlo/**` does not match a chunk starting with @."""
SUBSCRIBER_DETECTION = "dlo/**/@adv/sub/**"


def on_rig(suffix: str, rig: str = "*") -> str:
    return f"dlo/{rig}/{suffix}"


def advanced_of(key: str) -> str:
    """What the advanced publisher of `key` declares and puts: its cache queryable, heartbeat and token."""
    return f"{key}/@adv/pub/**"


@dataclass(frozen=True)
class Rights:
    """What one role may send to the router, as key expressions."""

    put: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    service: bool = True
    """a long-running service: puts its own health and keeps its own liveliness token"""


def rights_of(role: str, rig: str = "*") -> Rights:
    """A role's rights on `rig` (every rig: *), read from the table of keys."""
    writes = tuple(on_rig(k.suffix, rig) for k in ALL_KEYS if role in k.writers)
    queryables = {on_rig(k.suffix, rig) for k in ALL_KEYS if k.reply is not None}
    return Rights(put=tuple(k for k in writes if k not in queryables),
                  serve=tuple(k for k in writes if k in queryables),
                  query=tuple(on_rig(k.suffix, rig) for k in ALL_KEYS if role in k.askers),
                  service=role in SERVICES)


ROLES: dict[str, Rights] = {role: rights_of(role) for role in (*SERVICES, *CLIENTS)}
"""Every role of a secure stack. Only the controller may put robot/command and answer goals; only the operator
may put goals and act on the robot (clear, home, reset); the viewer only reads."""


def _rule(rule_id: str, messages: tuple[str, ...], flow: str, keys: tuple[str, ...]) -> dict:
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow", "key_exprs": list(keys)}


def role_rules(role: str, rights: Rights, rig: str = "*") -> list[dict]:
    """The ingress rules of one role on `rig` (ids prefixed with the role)."""
    own_health = (on_rig(f"health/{role}", rig),) if rights.service else ()
    own_token = (on_rig(f"{ALIVE}/{role}", rig),) if rights.service else ()
    everything, advanced = (EVERYTHING, ADVANCED) if rig == "*" else (f"dlo/{rig}/**", f"dlo/{rig}/**/@adv/**")
    wanted = [
        ("read", READ_MESSAGES, (everything, advanced)),
        ("history", ("query",), (advanced,)),
        ("detected", ("liveliness_token",), (f"{everything}/@adv/sub/**",)),
        ("put", ("put",), rights.put + own_health),
        ("cache", ("reply",), rights.put + own_health),
        ("advanced", ("put", "liveliness_token", "declare_queryable", "reply"),
         tuple(map(advanced_of, rights.put + own_health))),
        ("query", ("query",), rights.query),
        ("serve", ("declare_queryable", "reply"), rights.serve),
        ("alive", ("liveliness_token",), own_token),
    ]
    return [_rule(f"{role}-{name}", messages, "ingress", keys) for name, messages, keys in wanted if keys]


def access_control(roles: dict[str, Rights] = ROLES, operators: dict[str, list[str]] | None = None,
                   mtls: bool = False) -> dict:
    """The router's `access_control` block: deny by default; each role, authenticated by its user name (`mtls`:
    and by its client certificate's common name, both at once), gets its ingress rules, and every role may
    receive what the router forwards (egress). `operators`: further users by name, each with the operator's
    rights on the rigs listed (* for all)."""
    rules = [_rule("receive", ALL_MESSAGES, "egress", (EVERYTHING, ADVANCED))]
    subjects, policies = [], []
    grants = [(role, rights, "*") for role, rights in roles.items()]
    grants += [(name, rights_of("operator", rig), rig) for name, rigs in (operators or {}).items() for rig in rigs]
    mine_of: dict[str, list[str]] = {}
    for user, rights, rig in grants:
        mine = role_rules(user if rig == "*" else f"{user}@{rig}", rights, rig)
        rules += mine
        mine_of.setdefault(user, []).extend(r["id"] for r in mine)
    for user, mine in mine_of.items():
        subjects.append({"id": user, "usernames": [user], **({"cert_common_names": [user]} if mtls else {})})
        policies.append({"id": user, "subjects": [user], "rules": ["receive", *mine]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}

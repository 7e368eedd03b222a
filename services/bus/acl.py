"""Who may do what on a secured bus: the roles and the router's access-control list (pure, no I/O).

The router checks what each authenticated client sends it (ingress): a role's rights are the keys it may
put, query, serve and keep a liveliness token on. Every role may subscribe and receive (egress), except that
only what the ingress rules let through exists to be received. Keys are patterns over every rig (dlo/*/…).
"""

from __future__ import annotations

from dataclasses import dataclass, field

READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "liveliness_query", "declare_liveliness_subscriber")
EVERYTHING = "dlo/**"
HEALTH = "dlo/*/health/**"
ALIVE = "dlo/*/alive/**"


@dataclass(frozen=True)
class Rights:
    """What one role may send to the router, as key expressions."""

    put: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    service: bool = True
    """a long-running service: puts its health and keeps a liveliness token"""
    reads: tuple[str, ...] = field(default=(EVERYTHING,))


OPERATOR_PUTS = ("dlo/*/goal/**", "dlo/*/robot/home", "dlo/*/robot/reset")
OPERATOR_QUERIES = ("dlo/*/robot/clear",)

ROLES: dict[str, Rights] = {
    "controller": Rights(put=("dlo/*/robot/command", "dlo/*/goal/response", "dlo/*/goal/outcome",
                              "dlo/*/controller/**"),
                         query=("dlo/*/estimator/jacobian",)),
    "robot_io": Rights(put=("dlo/*/robot/state", "dlo/*/robot/fault", "dlo/*/robot/response", "dlo/*/features/twin",
                            "dlo/*/camera/**"),
                       serve=("dlo/*/robot/clear",)),
    "estimator": Rights(put=("dlo/*/estimator/log/**",), serve=("dlo/*/estimator/jacobian",)),
    "vision": Rights(put=("dlo/*/features/vision",)),
    "recorder": Rights(),
    "operator": Rights(put=OPERATOR_PUTS, query=OPERATOR_QUERIES, service=False),
    "viewer": Rights(service=False),
}
"""Every role of a secure stack. Only the controller may put robot/command; only the operator may act on goals
and on the robot (clear, home, reset); the viewer only reads."""


def _rule(rule_id: str, messages: tuple[str, ...], flow: str, keys: tuple[str, ...]) -> dict:
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow", "key_exprs": list(keys)}


def role_rules(role: str, rights: Rights) -> list[dict]:
    """The ingress rules of one role (ids prefixed with the role)."""
    put = rights.put + ((HEALTH,) if rights.service else ())
    wanted = [
        ("read", READ_MESSAGES, rights.reads),
        ("put", ("put",), put),
        ("query", ("query",), rights.query),
        ("serve", ("declare_queryable", "reply"), rights.serve),
        ("alive", ("liveliness_token",), (ALIVE,) if rights.service else ()),
    ]
    return [_rule(f"{role}-{name}", messages, "ingress", keys) for name, messages, keys in wanted if keys]


def access_control(roles: dict[str, Rights] = ROLES) -> dict:
    """The router's `access_control` block: deny by default; each role, authenticated by its user name, gets its
    ingress rules, and every role may receive what the router forwards (egress)."""
    rules = [_rule("receive", ALL_MESSAGES, "egress", (EVERYTHING,))]
    subjects, policies = [], []
    for role, rights in roles.items():
        mine = role_rules(role, rights)
        rules += mine
        subjects.append({"id": role, "usernames": [role]})
        policies.append({"id": role, "subjects": [role], "rules": ["receive", *(r["id"] for r in mine)]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}

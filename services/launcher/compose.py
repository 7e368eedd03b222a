"""Read deploy/compose.yaml into the plan `dlo up` runs: services in start order, commands, policies.

Only what a local process needs is read: `command`, `environment`, `depends_on`, `stop_grace_period`,
`profiles` and the `x-dlo` block (readiness and failure policy). Variables are interpolated as Docker
Compose does: `${NAME}`, `${NAME:-default}` (default when unset or empty), `${NAME-default}` (when unset),
`${NAME:+other}` (other when set and not empty), `${NAME+other}` (when set), `$$` for `$`. Profiles too: a service with `profiles` runs only when one of them is active, and the active
ones are COMPOSE_PROFILES of `env` (comma-separated, `*` for all), as `docker compose --profile P` does.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal, Mapping

import yaml
from pydantic import BaseModel, Field, model_validator

DEFAULT_COMPOSE = Path(__file__).resolve().parents[2] / "deploy" / "compose.yaml"
_VAR = re.compile(r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-+])([^}]*))?\}|\$([A-Za-z_][A-Za-z0-9_]*)")


def interpolate(text: str, env: Mapping[str, str]) -> str:
    def sub(m: re.Match) -> str:
        if m.group(0) == "$$":
            return "$"
        name = m.group(1) or m.group(4)
        value = env.get(name)
        op, default = m.group(2), m.group(3) or ""
        if op == ":-" and not value:
            return default
        if op == "-" and value is None:
            return default
        if op == ":+":
            return default if value else ""
        if op == "+":
            return default if value is not None else ""
        return value or ""

    return _VAR.sub(sub, text)


def parse_duration_s(text: str | int | float | None, default: float) -> float:
    """Compose durations ("10s", "1m30s", "500ms", 5) in seconds."""
    if text is None:
        return default
    if isinstance(text, (int, float)):
        return float(text)
    parts = re.findall(r"(\d+(?:\.\d+)?)(ms|us|h|m|s)", text)
    if not parts or "".join(a + b for a, b in parts) != text.replace(" ", ""):
        raise ValueError(f"not a duration: {text!r}")
    scale = {"h": 3600.0, "m": 60.0, "s": 1.0, "ms": 1e-3, "us": 1e-6}
    return sum(float(a) * scale[b] for a, b in parts)


class Supervision(BaseModel):
    """The x-dlo block of a service."""

    ready: Literal["port", "alive", "tcp", "none"] = Field(
        "alive", description="port: the router's TCP port accepts; alive: its liveliness token exists; tcp: "
                             "`address` (HOST:PORT) accepts TCP connections (a service off the bus)")
    address: str | None = Field(None, description="ready: tcp: HOST:PORT")

    @model_validator(mode="after")
    def _address_for_tcp(self) -> "Supervision":
        if self.ready == "tcp" and not (self.address and self.address.rpartition(":")[2].isdigit()):
            raise ValueError(f"ready: tcp needs address: HOST:PORT (got {self.address!r})")
        return self
    token: str | None = Field(None, description="liveliness token name (default: the service name)")
    on_failure: Literal["restart", "stop"] = Field("stop", description="what an unexpected exit does")
    max_restarts: int = Field(3, ge=0, description="restarts allowed within restart_window_s, then the stack stops")
    restart_window_s: float = Field(60.0, gt=0, description="window the restarts are counted in, s")
    ready_timeout_s: float = Field(60.0, gt=0, description="how long it may take to become ready, s")


class ServicePlan(BaseModel):
    name: str
    command: list[str]
    environment: dict[str, str] = Field(default_factory=dict)
    depends_on: list[str] = Field(default_factory=list)
    stop_grace_s: float = Field(10.0, description="SIGTERM, then SIGKILL after this, s")
    supervision: Supervision = Field(default_factory=Supervision)

    @property
    def token(self) -> str:
        return self.supervision.token or self.name


def _as_dict(env) -> dict[str, str]:
    if env is None:
        return {}
    if isinstance(env, list):
        return dict(item.split("=", 1) if "=" in item else (item, "") for item in env)
    return {str(k): "" if v is None else str(v) for k, v in env.items()}


def active_profiles(env: Mapping[str, str]) -> set[str]:
    return {p.strip() for p in (env.get("COMPOSE_PROFILES") or "").split(",") if p.strip()}


def enabled(spec: dict, active: set[str], env: Mapping[str, str]) -> bool:
    """Docker's rule: a service without profiles always runs; one with profiles when one of them is active."""
    profiles = {interpolate(str(p), env) for p in spec.get("profiles") or []}
    return not profiles or "*" in active or bool(profiles & active)


def load_plan(path: Path = DEFAULT_COMPOSE, env: Mapping[str, str] | None = None) -> list[ServicePlan]:
    """The enabled services of a compose file, interpolated with `env`, in an order where dependencies come first."""
    env = dict(env or {})
    doc = yaml.safe_load(Path(path).read_text())
    services = doc.get("services") or {}
    if not services:
        raise ValueError(f"{path}: no services")
    active = active_profiles(env)
    plans: dict[str, ServicePlan] = {}
    disabled = {name: list(spec.get("profiles")) for name, spec in services.items() if not enabled(spec, active, env)}
    for name, spec in services.items():
        if name in disabled:
            continue
        command = spec.get("command")
        if isinstance(command, str):
            command = command.split()
        if not command:
            raise ValueError(f"{path}: service {name} has no command")
        depends = spec.get("depends_on") or []
        if isinstance(depends, dict):  # Docker's long form: a dependency with `required: false` may be disabled
            depends = [d for d, how in depends.items()
                       if not (d in disabled and isinstance(how, dict) and how.get("required") is False)]
        supervision = {k: interpolate(v, env) if isinstance(v, str) else v for k, v in (spec.get("x-dlo") or {}).items()}
        plans[name] = ServicePlan(
            name=name,
            command=[interpolate(str(c), env) for c in command],
            environment={k: interpolate(v, env) for k, v in _as_dict(spec.get("environment")).items()},
            depends_on=list(depends),
            stop_grace_s=parse_duration_s(spec.get("stop_grace_period"), 10.0),
            supervision=Supervision.model_validate(supervision),
        )
    return _start_order(plans, path, disabled)


def _start_order(plans: dict[str, ServicePlan], path: Path, disabled: dict[str, list[str]]) -> list[ServicePlan]:
    order: list[ServicePlan] = []
    state: dict[str, str] = {}

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if state.get(name) == "done":
            return
        if name in disabled:
            raise ValueError(f"{path}: {chain[-1]} depends on {name}, which runs only with profile "
                             f"{' or '.join(disabled[name])} (COMPOSE_PROFILES)")
        if name not in plans:
            raise ValueError(f"{path}: {chain[-1]} depends on unknown service {name}")
        if state.get(name) == "visiting":
            raise ValueError(f"{path}: dependency cycle {' -> '.join((*chain, name))}")
        state[name] = "visiting"
        for dep in plans[name].depends_on:
            visit(dep, (*chain, name))
        state[name] = "done"
        order.append(plans[name])

    for name in plans:
        visit(name, ())
    return order

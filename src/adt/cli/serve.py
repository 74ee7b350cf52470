"""`adt serve`: the registry over HTTP; `adt tokens`: the named tokens it accepts."""

from __future__ import annotations

import contextlib
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import typer

from adt.cli._common import CreateRegistry, JsonOption, emit_json, help_summary, stderr, stdout
from adt.errors import ConfigError
from adt.registry.layout import MAX_OBJECT_BYTES

_SERVE_EXAMPLE = """

Example: adt serve --registry /srv/adt/registry --tokens /srv/adt/tokens.json --port 8765
"""

tokens_app = typer.Typer(
    rich_markup_mode=None,
    name="tokens",
    help="Named bearer tokens of `adt serve` (read: trucks, write: training, admin: moves "
    "production), stored hashed.\n\nExample: adt tokens add truck-17 --role read --tokens "
    "tokens.json",
    no_args_is_help=True,
)

TokensOption = Annotated[Path, typer.Option("--tokens", help="The tokens file (JSON).")]


def serve(
    registry: Annotated[Path | None, typer.Option(
        help="registry folder to serve (default $ADT_REGISTRY or <home>/registry)")] = None,
    home: Annotated[Path | None, typer.Option(help="workspace (ADT_HOME, ./.adt)")] = None,
    host: Annotated[str, typer.Option(help="address to bind (127.0.0.1: this machine only)")]
    = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port (0: any free one)", min=0, max=65535)]
    = 8765,
    tokens: Annotated[Path | None, typer.Option(
        help="tokens file (adt tokens add); without it the server is read-only and open")]
    = None,
    ssl_certfile: Annotated[Path | None, typer.Option(help="TLS certificate (PEM)")] = None,
    ssl_keyfile: Annotated[Path | None, typer.Option(help="TLS private key (PEM)")] = None,
    max_upload_mb: Annotated[float, typer.Option(
        help="largest artifact upload [MiB]", min=0.001, max=MAX_OBJECT_BYTES / (1 << 20))]
    = 1024.0,
    create: CreateRegistry = False,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no start-up line")] = False,
) -> None:
    """Serve a registry folder over HTTP: list, show, resolve, history, download; with
    --tokens also register and move aliases (API docs at /docs, offline too; endpoints in
    docs/http-api.md). Ctrl-C or SIGTERM stops it, exit 0."""
    import os

    from adt.cli._common import Workspace
    from adt.registry import LocalRegistry
    from adt.registry.server import bind_socket, create_app, uvicorn_server
    from adt.registry.tokens import load_tokens

    if registry is None and os.environ.get("ADT_REGISTRY", "").lower().startswith("http"):
        raise ConfigError("adt serve serves a folder: give --registry DIR")
    ws = Workspace.resolve(home, registry)
    if not isinstance(ws.registry, Path):
        raise ConfigError("adt serve serves a folder: give --registry DIR")
    ws.check_registry(create=create)
    if (ssl_certfile is None) != (ssl_keyfile is None):
        raise ConfigError("give both --ssl-certfile and --ssl-keyfile, or neither")
    for tls_file in (ssl_certfile, ssl_keyfile):
        if tls_file is not None and not tls_file.is_file():
            raise ConfigError(f"{tls_file}: no such file")
    store = load_tokens(tokens) if tokens is not None else None
    reg = LocalRegistry(ws.registry)
    app = create_app(reg, store, max_object_bytes=int(max_upload_mb * (1 << 20)))
    sock = bind_socket(host, port)
    bound = sock.getsockname()[1]
    scheme = "https" if ssl_certfile else "http"
    shown_host = f"[{host}]" if ":" in host else host
    url = f"{scheme}://{shown_host}:{bound}"
    options: dict[str, object] = {}
    if ssl_certfile is not None:
        options = {"ssl_certfile": str(ssl_certfile), "ssl_keyfile": str(ssl_keyfile)}
    server = uvicorn_server(app, **options)
    mode = "read-only, open" if store is None else f"{len(store.entries)} token(s)"
    if json_out:
        emit_json({"url": url, "registry": str(reg.root), "read_only": store is None})
    elif not quiet:  # one line, never wrapped (logs read it as one)
        stderr.print(f"serving {reg.root} at {url} ({mode}); Ctrl-C stops", highlight=False,
                     markup=False, soft_wrap=True)
    # uvicorn stops on SIGINT and SIGTERM, then raises the signal again: here a
    # KeyboardInterrupt (SIGTERM too: adt.cli.main raises it as one). A server's normal end.
    with contextlib.suppress(KeyboardInterrupt):
        server.run(sockets=[sock])
    if not (json_out or quiet):
        stderr.print(f"stopped serving {reg.root}", highlight=False, markup=False,
                     soft_wrap=True)


@tokens_app.command("add")
def add(
    name: Annotated[str, typer.Argument(metavar="NAME",
                                        help="token name, e.g. truck-17 or training")],
    role: Annotated[str, typer.Option(help="read | write | admin")] = "read",
    expires: Annotated[str | None, typer.Option(
        help="when it stops working: a date (2027-01-31: its start, UTC), a time "
        "(2027-01-31T12:00:00Z) or a duration (30d, 12h, 90m); default never")] = None,
    tokens: TokensOption = Path("tokens.json"),
    json_out: JsonOption = False,
) -> None:
    """Make a token: its hash goes into the tokens file, the token is printed once.

    Example: adt tokens add truck-17 --role read --expires 90d --tokens tokens.json
    """
    from adt.registry.tokens import add_token, parse_expiry

    expires_at = None if expires is None else parse_expiry(expires)
    token = add_token(tokens, name, role, expires_at)  # type: ignore[arg-type]  # checked inside
    until = "" if expires_at is None else f", expires {_utc(expires_at)}"
    if json_out:
        emit_json({"name": name, "role": role, "token": token, "tokens": str(tokens),
                   "expires_at": None if expires_at is None else _utc(expires_at)})
    else:
        stderr.print(f"token '{name}' ({role}{until}) added to {tokens}; it is shown only now:",
                     highlight=False, markup=False)
        stdout.print(token, highlight=False, markup=False)


@tokens_app.command("revoke")
def revoke(
    name: Annotated[str, typer.Argument(metavar="NAME", help="the token's name")],
    tokens: TokensOption = Path("tokens.json"),
    json_out: JsonOption = False,
) -> None:
    """Remove a token from the tokens file; a server using the file refuses it within a
    second, without a restart.

    Example: adt tokens revoke truck-17 --tokens tokens.json
    """
    from adt.registry.tokens import revoke_token

    entry = revoke_token(tokens, name)
    if json_out:
        emit_json({"name": entry.name, "role": entry.role, "revoked": True,
                   "tokens": str(tokens)})
    else:
        stderr.print(f"token '{entry.name}' ({entry.role}) revoked in {tokens}",
                     highlight=False, markup=False)


@tokens_app.command("list")
def list_tokens(tokens: TokensOption = Path("tokens.json"), json_out: JsonOption = False) -> None:
    """The names, roles and expiry times in a tokens file (never the tokens).

    Example: adt tokens list --tokens tokens.json
    """
    from adt.registry.tokens import read_token_file

    entries = read_token_file(tokens).tokens
    if json_out:
        emit_json({"tokens": [{"name": t.name, "role": t.role,
                               "expires_at": None if t.expires_at is None
                               else _utc(t.expires_at), "expired": t.expired()}
                              for t in entries]})
        return
    for t in entries:
        until = "never" if t.expires_at is None else _utc(t.expires_at)
        state = "\texpired" if t.expired() else ""
        stdout.print(f"{t.name}\t{t.role}\t{until}{state}", highlight=False, markup=False)


def _utc(when: datetime) -> str:
    """``when`` as ISO 8601 in UTC, to the second (``2027-01-31T00:00:00Z``)."""
    return when.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def register(app: typer.Typer) -> None:
    """Add ``adt serve`` and ``adt tokens``."""
    app.command("serve", short_help=help_summary(serve.__doc__),
                help=(serve.__doc__ or "") + _SERVE_EXAMPLE)(serve)
    app.add_typer(tokens_app, name="tokens")

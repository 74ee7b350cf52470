"""`adt serve`: the registry over HTTP; `adt tokens`: the named tokens it accepts."""

from __future__ import annotations

import contextlib
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from adt.cli import _executor_options as ex
from adt.cli._common import CreateRegistry, JsonOption, emit_json, help_summary, stderr, stdout
from adt.cli._ranges import MAX_JOBS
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
    service: Annotated[bool, typer.Option(
        "--service", help="also run the training service on --home: recordings in (adt push, "
        "--watch), ingest and retrain jobs by each site's [retraining] policy")] = False,
    watch: Annotated[Path | None, typer.Option(
        help="drop folder: DIR/<site>/<file or bag folder> is taken once complete "
        "(implies --service)")] = None,
    executor: ex.Executor = "local",
    workers: Annotated[int, typer.Option(
        help="jobs at once (worker processes, or Ray tasks)", min=1, max=MAX_JOBS)] = 2,
    ray_address: ex.RayAddress = None,
    webhooks: Annotated[Path | None, typer.Option(
        help="TOML of [[webhooks]] (url, secret | secret_file | secret_env, events): the "
        "service's events POSTed, signed")] = None,
    max_recording_mb: Annotated[float, typer.Option(
        help="largest recording upload [MiB]", min=1.0, max=1 << 20)] = 65536.0,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no start-up line")] = False,
) -> None:
    """Serve a registry folder over HTTP: list, show, resolve, history, download; with
    --tokens also register and move aliases (API docs at /docs, offline too; endpoints in
    docs/http-api.md). With --service (or --watch) also the training service: recordings
    pushed or dropped are ingested, and each site is retrained and gated as its policy says.
    Ctrl-C or SIGTERM stops it, exit 0."""
    import os

    from adt.cli._common import Workspace
    from adt.registry import LocalRegistry
    from adt.registry.server import create_app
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
    max_object_bytes = int(max_upload_mb * (1 << 20))
    with contextlib.ExitStack() as running:
        if service or watch is not None:
            from adt.cli._service_run import start_service

            app = start_service(running, ws.home, reg, store, executor=executor,
                                workers=workers, ray_address=ray_address, watch=watch,
                                webhooks=webhooks, max_object_bytes=max_object_bytes,
                                max_recording_bytes=int(max_recording_mb * (1 << 20)))
        else:
            app = create_app(reg, store, max_object_bytes=max_object_bytes)
        _run_server(app, reg, store, host=host, port=port, ssl_certfile=ssl_certfile,
                    ssl_keyfile=ssl_keyfile, json_out=json_out, quiet=quiet,
                    service=service or watch is not None)


def _run_server(app: Any, reg: Any, store: Any, *, host: str, port: int,
                ssl_certfile: Path | None, ssl_keyfile: Path | None, json_out: bool,
                quiet: bool, service: bool) -> None:
    """Bind, say where (one line, or the JSON), serve until Ctrl-C or SIGTERM."""
    from adt.registry.server import bind_socket, uvicorn_server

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
    if service:
        mode += ", training service"
    if json_out:
        emit_json({"url": url, "registry": str(reg.root), "read_only": store is None,
                   "service": service})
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
    role: Annotated[str, typer.Option(help="read | truck | write | admin")] = "read",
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

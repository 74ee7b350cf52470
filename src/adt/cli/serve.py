"""`adt serve`: the registry over HTTP; `adt tokens`: the named tokens it accepts."""

from __future__ import annotations

import contextlib
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from adt.cli import _executor_options as ex
from adt.cli._common import CreateRegistry, JsonOption, emit_json, help_summary, stderr, stdout
from adt.cli._ranges import MAX_JOBS
from adt.errors import ConfigError
from adt.registry import MAX_OBJECT_BYTES

if TYPE_CHECKING:
    from adt.registry import ServerLimits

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
    allow_plain_http: Annotated[bool, typer.Option(
        "--allow-plain-http", help="serve tokens over plain HTTP beyond this machine (the "
        "bearer tokens then cross the network readable by anyone on it); without it such a "
        "--host with --tokens needs --ssl-certfile and --ssl-keyfile")] = False,
    max_connections: Annotated[int, typer.Option(
        help="open connections at once; the next is answered 503", min=1, max=100_000)]
    = 1000,
    header_timeout: Annotated[float, typer.Option(
        help="seconds a client has from connecting (or a request's first byte) to the end "
        "of its headers; then 408 and closed", min=0.1, max=3600.0)] = 10.0,
    body_timeout: Annotated[float, typer.Option(
        help="longest pause [s] between two chunks of a request body; then 408 and closed",
        min=0.1, max=3600.0)] = 30.0,
    max_header_kb: Annotated[int, typer.Option(
        help="all header lines of one request together [KiB] (431 beyond)", min=1, max=1024)]
    = 64,
    max_headers: Annotated[int, typer.Option(
        help="header lines of one request (431 beyond)", min=1, max=10_000)] = 100,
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
    dashboard: Annotated[bool, typer.Option(
        help="the web UI at / (read-only without a token; admin actions with one typed into "
        "the page): docs/dashboard.md")] = True,
    json_out: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no start-up line")] = False,
) -> None:
    """Serve a registry folder over HTTP: list, show, resolve, history, download; with
    --tokens also register and move aliases (API docs at /docs, offline too; endpoints in
    docs/http-api.md; the web UI at /). With --service (or --watch) also the training
    service: recordings pushed or dropped are ingested, and each site is retrained and gated
    as its policy says. Ctrl-C or SIGTERM stops it, exit 0."""
    import os

    from adt.cli._common import Workspace
    from adt.registry import LocalRegistry, ServerLimits, create_app, load_tokens

    if registry is None and os.environ.get("ADT_REGISTRY", "").lower().startswith("http"):
        raise ConfigError("adt serve serves a folder: give --registry DIR")
    ws = Workspace.resolve(home, registry)
    if not isinstance(ws.registry, Path):
        raise ConfigError("adt serve serves a folder: give --registry DIR")
    ws.check_registry(create=create)
    _check_tls(ssl_certfile, ssl_keyfile)
    store = load_tokens(tokens) if tokens is not None else None
    plain_note = _check_plain_http(host, store is not None, ssl_certfile is not None,
                                   allow_plain_http)
    limits = ServerLimits(max_header_bytes=max_header_kb * 1024, max_headers=max_headers,
                          header_timeout_s=header_timeout, body_idle_timeout_s=body_timeout,
                          max_connections=max_connections)
    reg = LocalRegistry(ws.registry)
    max_object_bytes = int(max_upload_mb * (1 << 20))
    if store is not None and reg.exists():  # a writable server: a killed one's leftovers
        _collect_garbage(reg, quiet=quiet or json_out)
    with contextlib.ExitStack() as running:
        if service or watch is not None:
            from adt.cli._service_run import start_service

            app = start_service(running, ws.home, reg, store, executor=executor,
                                workers=workers, ray_address=ray_address, watch=watch,
                                webhooks=webhooks, max_object_bytes=max_object_bytes,
                                max_recording_bytes=int(max_recording_mb * (1 << 20)),
                                dashboard=dashboard)
        elif dashboard:
            from adt.dashboard import dashboard_app

            app = dashboard_app(reg, store, datasets=ws.home / "datasets",
                                max_object_bytes=max_object_bytes)
        else:
            app = create_app(reg, store, max_object_bytes=max_object_bytes)
        if plain_note is not None:
            stderr.print(plain_note, highlight=False, markup=False, soft_wrap=True)
        _run_server(app, reg, store, host=host, port=port, ssl_certfile=ssl_certfile,
                    ssl_keyfile=ssl_keyfile, json_out=json_out, quiet=quiet,
                    service=service or watch is not None, limits=limits)


def _collect_garbage(reg: Any, *, quiet: bool) -> None:
    """Remove what writers killed before this start left (``adt registry gc --apply``'s
    default age); say so in one line where there was any, or why it could not."""
    from adt.registry import garbage

    try:
        found = garbage(reg, apply=True)
    except OSError as exc:
        stderr.print(f"warning: {reg.root}: leftovers not removed ({exc.strerror or exc})",
                     highlight=False, markup=False, soft_wrap=True)
        return
    if found.paths and not quiet:
        stderr.print(f"removed {len(found.paths)} leftover file(s) of killed writers "
                     f"({found.bytes} bytes) from {reg.root}", highlight=False, markup=False,
                     soft_wrap=True)


def _check_tls(certfile: Path | None, keyfile: Path | None) -> None:
    """Both files or neither; each a PEM file that TLS can load as a certificate and its key
    (one line naming the file otherwise)."""
    import ssl

    if (certfile is None) != (keyfile is None):
        raise ConfigError("give both --ssl-certfile and --ssl-keyfile, or neither")
    if certfile is None or keyfile is None:
        return
    for tls_file in (certfile, keyfile):
        if not tls_file.is_file():
            raise ConfigError(f"{tls_file}: no such file")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        context.load_cert_chain(str(certfile), str(keyfile))
    except ssl.SSLError as exc:
        reason = exc.reason or str(exc)
        raise ConfigError(f"{certfile}, {keyfile}: not a PEM certificate and its private key "
                          f"({reason})") from None
    except OSError as exc:
        raise ConfigError(f"{certfile}: {exc.strerror or exc}") from None


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve beyond this machine


def _check_plain_http(host: str, tokens: bool, tls: bool, allowed: bool) -> str | None:
    """Refuse tokens over plain HTTP beyond loopback unless ``allowed``; then the warning
    line to print (None where there is nothing to say)."""
    if not tokens or tls or _is_loopback(host):
        return None
    why = (f"--host {host} with --tokens over plain HTTP: the bearer tokens cross the "
           "network in clear text, readable and reusable by anyone on it")
    if not allowed:
        raise ConfigError(f"{why}; give --ssl-certfile and --ssl-keyfile, or "
                          "--allow-plain-http to accept that")
    return f"warning: {why} (--allow-plain-http)"


def _run_server(app: Any, reg: Any, store: Any, *, host: str, port: int,
                ssl_certfile: Path | None, ssl_keyfile: Path | None, json_out: bool,
                quiet: bool, service: bool, limits: ServerLimits) -> None:
    """Bind, say where (one line, or the JSON), serve until Ctrl-C or SIGTERM."""
    from adt.registry import bind_socket, uvicorn_server

    sock = bind_socket(host, port)
    bound = sock.getsockname()[1]
    scheme = "https" if ssl_certfile else "http"
    shown_host = f"[{host}]" if ":" in host else host
    url = f"{scheme}://{shown_host}:{bound}"
    options: dict[str, object] = {}
    if ssl_certfile is not None:
        options = {"ssl_certfile": str(ssl_certfile), "ssl_keyfile": str(ssl_keyfile)}
    server = uvicorn_server(app, limits, **options)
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
    if store is not None:
        store.uses.flush()  # the last uses noted since the last batch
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
    from adt.registry import add_token, parse_expiry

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
    from adt.registry import revoke_token

    entry = revoke_token(tokens, name)
    if json_out:
        emit_json({"name": entry.name, "role": entry.role, "revoked": True,
                   "tokens": str(tokens)})
    else:
        stderr.print(f"token '{entry.name}' ({entry.role}) revoked in {tokens}",
                     highlight=False, markup=False)


@tokens_app.command("list")
def list_tokens(tokens: TokensOption = Path("tokens.json"), json_out: JsonOption = False) -> None:
    """The names, roles, expiry and last-used times in a tokens file (never the tokens;
    a server writes the last uses at most every 30 s and when it stops).

    Example: adt tokens list --tokens tokens.json
    """
    from adt.registry import read_last_used, read_token_file

    entries = read_token_file(tokens).tokens
    used = read_last_used(tokens)
    if json_out:
        emit_json({"tokens": [{"name": t.name, "role": t.role,
                               "expires_at": None if t.expires_at is None
                               else _utc(t.expires_at), "expired": t.expired(),
                               "last_used_at": _utc(used[t.name]) if t.name in used else None}
                              for t in entries]})
        return
    for t in entries:
        until = "never" if t.expires_at is None else _utc(t.expires_at)
        last = f"used {_utc(used[t.name])}" if t.name in used else "never used"
        state = "\texpired" if t.expired() else ""
        stdout.print(f"{t.name}\t{t.role}\t{until}\t{last}{state}", highlight=False,
                     markup=False)


def _utc(when: datetime) -> str:
    """``when`` as ISO 8601 in UTC, to the second (``2027-01-31T00:00:00Z``)."""
    return when.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def register(app: typer.Typer) -> None:
    """Add ``adt serve`` and ``adt tokens``."""
    app.command("serve", short_help=help_summary(serve.__doc__),
                help=(serve.__doc__ or "") + _SERVE_EXAMPLE)(serve)
    app.add_typer(tokens_app, name="tokens")

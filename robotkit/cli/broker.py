"""``robotkit broker init``: a mosquitto config where each board and trainer has its own
login and may touch only its own topics."""

from __future__ import annotations

from pathlib import Path

import click

from robotkit.devices.broker_config import (
    FILES,
    BrokerConfigError,
    BrokerFiles,
    BrokerPlan,
    TlsFiles,
    Trainer,
    write_broker_config,
)
from robotkit.devices.transports.mqtt import PASSWORD_VARIABLE


@click.group()
def broker() -> None:
    """Set up an MQTT broker for robotkit's boards and trainers."""


@broker.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--board", "boards", multiple=True, metavar="ROBOT_ID", help="A board (repeat).")
@click.option(
    "--trainer",
    "trainers",
    multiple=True,
    metavar="NAME=ROBOT_ID[,ROBOT_ID]",
    help="A trainer and the boards it may drive (repeat).",
)
@click.option("--port", type=int, default=None, help="Listener port [1883; 8883 with TLS].")
@click.option(
    "--host",
    default="localhost",
    show_default=True,
    help="The broker's address as clients reach it (goes into the URLs).",
)
@click.option("--bind", default=None, metavar="ADDRESS", help="Listen on this address only.")
@click.option("--tls-cert", type=click.Path(path_type=Path), help="PEM certificate: mqtts.")
@click.option("--tls-key", type=click.Path(path_type=Path), help="PEM key of --tls-cert.")
@click.option(
    "--tls-ca", type=click.Path(path_type=Path), help="CA of --tls-cert [the cert itself]."
)
@click.option(
    "--quiet-log",
    is_flag=True,
    help="No debug log: smaller, but denied publishes are no longer recorded.",
)
@click.option("--force", is_flag=True, help="Replace the files of an earlier init.")
def init(
    out_dir: Path,
    boards: tuple[str, ...],
    trainers: tuple[str, ...],
    port: int | None,
    host: str,
    bind: str | None,
    tls_cert: Path | None,
    tls_key: Path | None,
    tls_ca: Path | None,
    quiet_log: bool,
    force: bool,
) -> None:
    """Write OUT_DIR/mosquitto.conf, passwords, acl and credentials.toml (0600)."""
    try:
        plan = BrokerPlan(
            boards=boards,
            trainers=tuple(Trainer.parse(text) for text in trainers),
            port=port,
            host=host,
            bind=bind,
            tls=_tls(tls_cert, tls_key, tls_ca),
            log_denials=not quiet_log,
        )
        files = write_broker_config(out_dir, plan, force=force)
    except BrokerConfigError as error:
        raise click.ClickException(str(error)) from None
    click.echo(_summary(plan, files))


def _tls(cert: Path | None, key: Path | None, ca: Path | None) -> TlsFiles | None:
    if cert is None and key is None:
        if ca is not None:
            raise BrokerConfigError("--tls-ca needs --tls-cert and --tls-key")
        return None
    if cert is None or key is None:
        raise BrokerConfigError("TLS needs both --tls-cert and --tls-key")
    return TlsFiles(cert.resolve(), key.resolve(), ca.resolve() if ca else None)


def _summary(plan: BrokerPlan, files: BrokerFiles) -> str:
    lines = [
        f"wrote {', '.join(str(files.folder / name) for name in FILES)}",
        f"  {files.credentials} (mode 0600) holds each user's password",
        f"start the broker: mosquitto -c {files.config}",
        f"  log: {files.log}"
        + ("" if not plan.log_denials else f" (denials: grep -E 'Denied|not auth' {files.log})"),
    ]
    for account in files.accounts:
        lines.append(f"{account.user} ({account.role}):")
        lines += [f"  {plan.url(account.user, robot)}" for robot in account.robot_ids]
    lines.append(f"each URL takes its password from ${PASSWORD_VARIABLE}")
    if plan.host in ("localhost", "127.0.0.1"):
        lines.append("boards on WiFi need --host with this machine's address on the network")
    return "\n".join(lines)

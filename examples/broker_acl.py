"""Who may drive the robot: a mosquitto config with a login per board and per trainer.

Writes what ``robotkit broker init`` writes into a temporary folder and prints the ACL and
the URLs. With mosquitto installed it also starts the broker, serves the pendulum twin as
board ``pendulum-01``, lets its owner alice take a step, and shows that bob, who owns
another board, is refused at the broker (the log line says so).

    python examples/broker_acl.py

The same from the command line:

    robotkit broker init broker/ --board pendulum-01 --board pendulum-02 \\
        --trainer alice=pendulum-01 --trainer bob=pendulum-02
"""

import tempfile
import time
from pathlib import Path

import numpy as np

from robotkit.devices import DeviceTimeout, make_device
from robotkit.devices.broker_config import BrokerPlan, Trainer, write_broker_config
from robotkit.devices.local_broker import LocalBroker, find_mosquitto, free_port
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.twin import make_twin
from robotkit.robots.pendulum import PENDULUM

folder = Path(tempfile.mkdtemp(prefix="robotkit-broker-"))
plan = BrokerPlan(
    boards=("pendulum-01", "pendulum-02"),
    trainers=(Trainer("alice", ("pendulum-01",)), Trainer("bob", ("pendulum-02",))),
    port=free_port(),
    host="127.0.0.1",
    bind="127.0.0.1",
)
files = write_broker_config(folder, plan)
print(f"wrote {folder}; its acl:\n")
print((folder / "acl").read_text())
for account in files.accounts:
    print(f"{account.user}: {', '.join(plan.url(account.user, r) for r in account.robot_ids)}")
passwords = {account.user: account.password for account in files.accounts}


def url(user: str, query: str) -> str:
    """``user``'s URL for pendulum-01, its password in it (a script; on a command line
    leave it out and set $ROBOTKIT_MQTT_PASSWORD)."""
    return plan.url(user, "pendulum-01", passwords[user]) + query


if find_mosquitto() is None:
    print("\nmosquitto is not installed: start it with  mosquitto -c", files.config)
    raise SystemExit(0)
broker = LocalBroker(files.config, plan.port).start()
try:
    twin = make_twin(PENDULUM, "twin", discrete=False)
    board = MqttTransport(MqttAddress.parse(url("board-pendulum-01", "")), role="device")
    with ServerThread(DeviceServer(twin, board, lockstep=True)) as server:  # type: ignore[arg-type]
        alice = make_device(PENDULUM, url("trainer-alice", "?period=0&timeout=2"))
        alice.reset(seed=0)
        reading = alice.step(np.ones(1, np.float32))
        print(f"\nalice drives pendulum-01: servo command {reading.observation[5]:+.3f}")
        try:
            make_device(PENDULUM, url("trainer-bob", "?command_timeout=0.5"))
        except DeviceTimeout as error:
            print(f"bob tries pendulum-01: {error}")
        alice.close()
        print(f"the twin took {server.stats.actions} action(s), all alice's")
    time.sleep(0.2)
    denied = [line for line in files.log.read_text().splitlines() if "Denied" in line]
    print("the broker's log:", *denied[:2], sep="\n  ")
finally:
    broker.stop()

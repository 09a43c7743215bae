"""docs/bus.md's message tables are the schemas' (shokunin.messages), and the drivers send what
the schemas say."""

import time
from pathlib import Path

import pytest

from shokunin.bus import BusClient, free_endpoint, open_session
from shokunin.drivers.host import DriverHost
from shokunin.messages import DEVICES, Message, markdown

ROOT = Path(__file__).parent.parent


@pytest.mark.parametrize("device", list(DEVICES))
def test_the_message_tables_of_the_bus_doc_are_the_rendered_ones(device):
    text = (ROOT / "docs" / "bus.md").read_text()
    section = text.split(f"### {device} (`shokunin/<cell>/{device}/...`)\n", 1)[1]
    table = section[section.index("| key |") :].split("\n\n", 1)[0] + "\n"
    assert table == markdown(device)


def fits(message: dict, model: type[Message]) -> None:
    """Every field the model has and no other (``ok``, a binary reply's data and a state's clock
    aside), each of its type."""
    fields = {name: value for name, value in message.items() if name not in ("ok", "data", "clock")}
    assert set(fields) == set(model.model_fields), (model.__name__, sorted(fields))
    model.model_validate(fields)


def test_the_drivers_replies_and_states_are_as_their_schemas_say():
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="bend", rate=4.0)
    client = BusClient(open_session(connect=[endpoint]))
    try:
        schemas = {device: {key: reply for key, _, reply in rows} for device, rows in DEVICES.items()}
        for device in DEVICES:
            assert client.wait_alive(device, 10.0), device
            client.state(device)
        for device, command in (
            ("arm", "stop"),
            ("arm", "stiffen"),
            ("gripper", "open"),
            ("gripper", "close"),
            ("ft", "trace"),
            ("camera", "capture"),
            ("bender", "home"),
            ("bender", "stop"),
        ):
            fits(client.request(device, command, timeout_s=10.0), schemas[device][command])
        end = time.monotonic() + 5.0
        while any(client.state(device) is None for device in DEVICES) and time.monotonic() < end:
            time.sleep(0.01)
        for device in DEVICES:
            fits(client.state(device).message, schemas[device]["state"])
    finally:
        client.close()
        client.session.close()
        host.close()

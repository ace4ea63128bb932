"""The Python client against a real server. The e2e test `python_client`
(tests/e2e/python_client.rs) starts the server with the text model, uploads
robot_a's graph, and sets:

  COGRAPH_URL         the server's REST base
  COGRAPH_TEST_LABEL  the label of an object robot_a saw
"""

import os

import pytest

from cograph import Client, CographError, Delta, Node

URL = os.environ.get("COGRAPH_URL")
LABEL = os.environ.get("COGRAPH_TEST_LABEL")
pytestmark = pytest.mark.skipif(not URL, reason="COGRAPH_URL not set: run through the e2e test python_client")


@pytest.fixture
def client():
    with Client(URL) as c:
        yield c


def test_robots_and_the_map(client):
    robots = {r.robot: r for r in client.robots()}
    a = robots["robot_a"]
    assert a.version == 1 and a.alignment.aligned and a.nodes > 0 and a.bytes_received > 0
    # Uploaded as JSON with raw features: every node counted at the raw tier.
    assert a.tiers == {"raw": a.nodes}
    m = client.map()
    assert len(m.nodes) == a.nodes
    assert all(n.robots == ["robot_a"] for n in m.nodes)
    assert all(n.feature is None for n in m.nodes)
    ids = {n.id for n in m.nodes}
    assert all(a in ids and b in ids for a, b in m.edges)


def test_the_map_history_lists_each_delta_and_looks_back_at_it(client):
    history = client.map_history()
    assert [(c.robot, c.seq) for c in history][:1] == [("robot_a", 1)]
    # The map as the first delta left it is the map then.
    first = client.map(at=history[0].at)
    assert {n.id for n in first.nodes} <= {n.id for n in client.map().nodes}
    assert all(n.robots == ["robot_a"] for n in first.nodes)


def test_a_text_query_finds_the_object(client):
    hits = client.query(text=LABEL, k=3)
    assert hits and hits[0].label == LABEL
    assert hits[0].score >= hits[-1].score


def test_an_embedding_query_finds_the_node_it_came_from(client):
    m = client.map(features=True)
    target = m.nodes[len(m.nodes) // 2]
    hits = client.query(embedding=target.feature, k=1)
    assert hits[0].node == target.id


def test_a_pushed_delta_lands_and_errors_carry_the_service_code(client):
    m = client.map(features=True)
    seen = m.nodes[0]
    delta = Delta(
        seq=1,
        heading=0.0,
        nodes=[Node(id=1, position=(0.0, 0.0, 0.5), size=(0.3, 0.3, 0.3), label=seen.label, feature=seen.feature)],
    )
    receipt = client.push("py_robot", delta)
    assert receipt.robot == "py_robot" and receipt.version == 1 and receipt.bytes > 0
    assert "py_robot" in {r.robot for r in client.robots()}
    # A gap in the sequence is refused, with the service's reason.
    with pytest.raises(CographError) as e:
        client.push("py_robot", Delta(seq=3))
    assert e.value.status == 409
    # Input checked on this side too.
    with pytest.raises(ValueError):
        client.query(k=3)


def test_the_spark_dsg_export_loads_in_spark_dsg(client, tmp_path):
    import spark_dsg
    path = tmp_path / "map.json"
    client.export_spark_dsg(path)
    g = spark_dsg.DynamicSceneGraph.load(str(path))
    m = client.map(features=True)
    assert g.num_nodes() == len(m.nodes)
    objects = g.get_layer(spark_dsg.DsgLayers.OBJECTS)
    assert objects.num_nodes() == len(m.nodes)
    assert objects.num_edges() == len(m.edges)
    for n in m.nodes:
        node = g.get_node(spark_dsg.NodeSymbol("O", n.id).value)
        attrs = node.attributes
        assert attrs.name == n.label
        assert attrs.position == pytest.approx(n.position, abs=1e-5)
        assert list(attrs.bounding_box.dimensions) == pytest.approx(n.size, abs=1e-5)
        assert list(attrs.semantic_feature.flatten()) == pytest.approx(n.feature, abs=1e-5)


def test_the_change_feed_opens_with_a_snapshot(client):
    first = next(iter(client.changes()))
    assert first.snapshot
    assert {n.id for n in first.upserted} == {n.id for n in client.map().nodes}


def test_copies_of_a_delta_sent_at_once_all_land(client):
    """8 copies at once: the ones that find the first still being stored are
    told 503 and sent again by the client; each ends with the same receipt."""
    import threading

    seen = client.map(features=True).nodes[0]
    delta = Delta(
        seq=1,
        heading=0.0,
        nodes=[
            Node(id=i, position=(0.3 * i, 0.0, 0.5), size=(0.3, 0.3, 0.3), label=seen.label, feature=seen.feature)
            for i in range(1, 41)
        ],
    )
    start = threading.Barrier(8)
    receipts, errors = [], []

    def send():
        with Client(URL) as c:
            start.wait()
            try:
                receipts.append(c.push("py_copies", delta))
            except CographError as e:
                errors.append(e)

    threads = [threading.Thread(target=send) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert len(receipts) == 8 and {r.version for r in receipts} == {1}


def test_a_backup_is_a_database_holding_every_delta(client, tmp_path):
    import sqlite3
    if os.environ.get("COGRAPH_TEST_STORE") == "postgres":
        # A backup copies a SQLite file; the server's PostgreSQL store
        # answers 501 (tests/e2e/postgres.rs checks that).
        pytest.skip("the server runs on PostgreSQL: a backup is a SQLite file's")
    path = tmp_path / "backup.db"
    info = client.backup(path)
    assert info["bytes"] == path.stat().st_size > 0
    db = sqlite3.connect(str(path))
    try:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        (deltas, last) = db.execute("SELECT count(*), max(ingest_order) FROM deltas").fetchone()
    finally:
        db.close()
    assert info["deltas"] == deltas >= 1
    assert info["last_order"] == last
    assert sum(r.version for r in client.robots()) >= deltas


def test_a_map_of_its_own_keeps_its_robots_apart(client):
    made = client.create_map("py-site")
    assert made["name"] == "py-site" and made["thresholds"] == client.info()["thresholds"]
    assert client.create_map("py-site") == made, "the same request again answers the map"
    assert [m["name"] for m in client.maps()][:1] == ["default"]
    assert "py-site" in {m["name"] for m in client.maps()}
    seen = client.map(features=True).nodes[0]
    with Client(URL, map="py-site") as site:
        assert site.robots() == []
        delta = Delta(
            seq=1,
            heading=0.0,
            nodes=[Node(id=1, position=(0.0, 0.0, 0.5), size=(0.3, 0.3, 0.3), label=seen.label, feature=seen.feature)],
        )
        site.push("py_site_robot", delta)
        assert [r.robot for r in site.robots()] == ["py_site_robot"]
        assert len(site.map().nodes) == 1
    assert "py_site_robot" not in {r.robot for r in client.robots()}
    with Client(URL, map="nowhere") as none:
        with pytest.raises(CographError) as e:
            none.robots()
        assert e.value.status == 404

"""Uploads are sent again while the service says the refusal is transient
(503 with Retry-After), and not when it is not; no server needed."""

import httpx
import pytest

from cograph import Client, CographError, Delta

RECEIPT = {
    "robot": "r",
    "version": 1,
    "alignment": {"state": "aligned", "yaw": 0.0, "translation": [0, 0, 0], "matched_pairs": 0, "inliers": 0},
    "global_nodes_created": 0,
    "global_nodes_merged": 0,
    "bytes": 10,
}


def client_answering(answers):
    """A Client whose transport answers ``answers`` in turn; the requests it saw."""
    seen = []

    def handler(request):
        seen.append(request)
        status, body, headers = answers[min(len(seen), len(answers)) - 1]
        return httpx.Response(status, json=body, headers=headers)

    c = Client("http://cograph.invalid")
    c._http = httpx.Client(base_url="http://cograph.invalid", transport=httpx.MockTransport(handler))
    return c, seen


def unavailable(code):
    return (503, {"error": {"code": code, "message": "later"}}, {"retry-after": "0"})


def test_a_transient_refusal_is_sent_again_until_it_lands():
    c, seen = client_answering([unavailable("in_flight"), unavailable("shutting_down"), (200, RECEIPT, {})])
    receipt = c.push("r", Delta(seq=1))
    assert receipt.version == 1 and len(seen) == 3


def test_writes_stopped_and_client_errors_are_not_retried():
    c, seen = client_answering([unavailable("writes_stopped")])
    with pytest.raises(CographError) as e:
        c.push("r", Delta(seq=1))
    assert e.value.status == 503 and e.value.retry_after == 0 and len(seen) == 1
    c, seen = client_answering([(409, {"error": {"code": "seq_gap", "message": "gap"}}, {})])
    with pytest.raises(CographError):
        c.push("r", Delta(seq=3))
    assert len(seen) == 1

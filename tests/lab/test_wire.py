import struct

from hypothesis import given
from hypothesis import strategies as st

from lab.soak.wire import compare

NODES = (1, 2, 3, 4, 5, 6)


def frames_for(sent: list[tuple[int, ...]], before: int = 0, after: int = 0) -> list[tuple[int, bytes]]:
    out: list[tuple[int, bytes]] = []
    for cyc in [sent[0]] * before + sent + [sent[-1]] * after:
        for n, target in zip(NODES, cyc, strict=True):
            out.append((0x200 + n, struct.pack("<Hi", 0x0F, target)))
        out.append((0x700 + 3, b"\x05"))  # a heartbeat in between is not a setpoint
        out.append((0x080, b""))
    return out


ticks = st.lists(st.tuples(*[st.integers(0, 190_000)] * 6), min_size=3, max_size=60)


@given(ticks, st.integers(0, 5), st.integers(0, 5))
def test_an_honest_wire_matches(sent: list[tuple[int, ...]], before: int, after: int) -> None:
    sent = [(0,) * 6, *sent]
    chk = compare(frames_for(sent, before, after), sent, NODES)
    assert chk.ok, chk
    assert chk.matched == len(sent)


def test_lost_duplicated_and_wrong_are_counted() -> None:
    sent = [(0,) * 6] + [tuple(k * 100 + i for i in range(6)) for k in range(1, 20)]
    frames = frames_for(sent)
    per = 8  # frames per cycle above
    # drop tick 5's cycle entirely
    lost = frames[: 5 * per] + frames[6 * per:]
    chk = compare(lost, sent, NODES)
    assert (chk.lost, chk.duplicated, chk.wrong) == (1, 0, 0)
    # repeat tick 7's cycle
    dup = frames[: 8 * per] + frames[7 * per: 8 * per] + frames[8 * per:]
    chk = compare(dup, sent, NODES)
    assert (chk.lost, chk.duplicated, chk.wrong) == (0, 1, 0)
    # change one target of tick 9
    wrong = list(frames)
    wrong[9 * per + 2] = (0x203, struct.pack("<Hi", 0x0F, 1))
    chk = compare(wrong, sent, NODES)
    assert (chk.lost, chk.duplicated, chk.wrong) == (0, 0, 1)
    # drop one RPDO inside tick 11's cycle, send another twice in tick 12's
    holes = list(frames)
    holes[12 * per + 1] = holes[12 * per]
    del holes[11 * per + 4]
    chk = compare(holes, sent, NODES)
    # tick 12 lost node 2 to the copy of node 1, tick 11 lost node 5
    assert chk.lost_frames == 2 and chk.duplicated_frames == 1
    assert not chk.ok

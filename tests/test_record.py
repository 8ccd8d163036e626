import json
import subprocess
import sys

from fusion_svc import wire
from fusion_svc.pipes import FifoReader, FifoWriter
from fusion_svc.record import Recorder
from fusion_svc.recording import read_recording
from fusion_svc.sim.world import WorldState, WorldWriter, world_path
from tests.test_wire import command, track


def test_recorder_captures_taps_and_world_without_stealing(fifo_dir, tmp_path):
    out = tmp_path / "run.msgpack"
    rec = Recorder(fifo_dir, out)
    r = FifoReader(fifo_dir / "track.xbox360")
    w = FifoWriter(fifo_dir / "track.xbox360")
    ww = WorldWriter(world_path(fifo_dir))
    ww.write(WorldState(t=1.0, depth_mm=700.0))
    for _ in range(5):
        w.send(track(seq=w.next_seq))
    rec.poll(0.1)
    assert len(r.read()) == 5  # the real reader got every frame
    rec.close()
    records, dec = read_recording(out)
    pipes = [x["pipe"] for x in records]
    assert pipes.count("track.xbox360") == 5 and pipes.count("world") == 1
    assert wire.from_map(records[0]["frame"]).seq == 0
    assert dec.garbage_bytes == 0


def test_decode_prints_json_lines_and_survives_garbage(tmp_path):
    f = tmp_path / "stream.bin"
    f.write_bytes(wire.encode(track()) + b"\x00\xffjunk" + wire.encode(command()))
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "decode", str(f)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert [x["type"] for x in lines] == ["track", "command"]
    assert "garbage" in out.stderr


def test_decode_missing_file_is_a_clear_error(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "decode", str(tmp_path / "no")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78 and "cannot open" in out.stderr


def test_export_and_replay_round_trip(fifo_dir, tmp_path):
    from fusion_svc.wire import pack_map, to_json_dict

    rec = tmp_path / "run.msgpack"
    with open(rec, "wb") as f:
        for i in range(3):
            f.write(
                pack_map(
                    {
                        "pipe": "track.xbox360",
                        "t_rx": 10.0 + 0.01 * i,
                        "frame": to_json_dict(track(seq=i)),
                    }
                )
            )
        f.write(pack_map({"pipe": "command", "t_rx": 10.05, "frame": to_json_dict(command())}))
    out = subprocess.run(
        [sys.executable, "-m", "fusion_svc", "export", str(rec), "--out", str(tmp_path / "csv")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    lines = (tmp_path / "csv" / "track.xbox360.csv").read_text().splitlines()
    assert len(lines) == 4 and "x[0]" in lines[0] and "P[1][1]" in lines[0]
    r = FifoReader(fifo_dir / "track.xbox360")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "fusion_svc",
            "replay",
            str(rec),
            "--fifo-dir",
            str(fifo_dir),
            "--speed",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert [f.seq for f in r.read()] == [0, 1, 2]

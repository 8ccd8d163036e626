from fusion_svc.sim.world import WorldReader, WorldState, WorldWriter


def test_world_round_trip_between_writer_and_reader(tmp_path):
    path = tmp_path / "sim.world"
    r = WorldReader(path)
    assert r.read() is None  # no writer yet
    w = WorldWriter(path)
    w.write(WorldState(t=1.5, depth_mm=700.0, inlet_mA=100.0))
    assert r.read() == WorldState(t=1.5, depth_mm=700.0, inlet_mA=100.0)
    w.write(WorldState(t=1.6, depth_mm=699.0))
    assert r.read().depth_mm == 699.0
    # a restarted writer keeps the sequence even and readers keep working
    w.close()
    w2 = WorldWriter(path)
    w2.write(WorldState(t=2.0, depth_mm=698.0))
    assert r.read().depth_mm == 698.0

"""One source of defaults: a node, its offline command and a bare core object run the same configuration.

The primary node, ``limu-damping process`` and ``PrimaryProcessor()``; the secondary node,
``limu-damping process`` and ``SecondaryProcessor()``; the simulator node, ``limu-damping simulate``
and ``Simulator()``. The nodes are built in-process (their parameters come
from config/*.yaml through the ROS parameter machinery), the commands run on a short bag with the core
class replaced by a spy that records the configuration it is given; the configurations are compared as
objects (frozen dataclasses: every field, nested groups included).
"""
from __future__ import annotations

import dataclasses

import pytest

rclpy = pytest.importorskip('rclpy')

from limu_damping.cli.main import main  # noqa: E402
from limu_damping.core.primary.processor import PrimaryProcessor  # noqa: E402
from limu_damping.core.secondary import processor as secondary_module  # noqa: E402
from limu_damping.core.sim import simulator as sim_module  # noqa: E402
from limu_damping.offline import process as process_module  # noqa: E402


def _node_attr(factory, attr, args=()):
    """Build a node in-process on its own context, return ``attr(node)``, tear it down."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['test', '--ros-args', *args] if args else None)
    try:
        node = factory(context=ctx)
        try:
            return attr(node)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.live
def test_primary_node_process_and_bare_processor_run_one_configuration(tmp_path, monkeypatch, capsys):
    from limu_damping.nodes.primary_processing import PrimaryProcessing
    node_config = _node_attr(PrimaryProcessing, lambda n: n.proc.config)

    seen = []

    class Spy(PrimaryProcessor):
        def __init__(self, config=None, **kw):
            seen.append(config)
            super().__init__(config, **kw)

    raw, out = tmp_path / 'raw', tmp_path / 'out'
    assert main(['simulate', '--scenario', 'static', '--duration', '3', '--seed', '3', '--out', str(raw),
                 '--no-progress']) == 0
    monkeypatch.setattr(process_module, 'PrimaryProcessor', Spy)
    assert main(['process', str(raw), '--out', str(out), '--quiet', '--no-secondary']) == 0
    capsys.readouterr()
    main_pass, free_run, open_loop = seen                    # the node's pass and the two variants
    assert main_pass == node_config
    assert PrimaryProcessor().config == node_config
    # the evaluation variants differ from the node's configuration in their one documented field
    assert free_run == dataclasses.replace(node_config, drift=dataclasses.replace(
        node_config.drift, invariant_until_s=free_run.drift.invariant_until_s))
    assert free_run.drift.invariant_until_s > 0.0
    assert open_loop == dataclasses.replace(node_config, drift=dataclasses.replace(node_config.drift,
                                                                                   K_omega=0.0))


@pytest.mark.live
def test_secondary_node_process_and_bare_processor_run_one_configuration(tmp_path, monkeypatch, capsys):
    from limu_damping.nodes.secondary_processing import SecondaryProcessing
    node_config = _node_attr(SecondaryProcessing, lambda n: n.proc.config)

    seen = []
    real = secondary_module.SecondaryProcessor

    class Spy(real):
        def __init__(self, config=None, **kw):
            seen.append(config)
            super().__init__(config, **kw)

    raw, out = tmp_path / 'raw', tmp_path / 'out'
    assert main(['simulate', '--scenario', 'static', '--duration', '3', '--seed', '3', '--out', str(raw),
                 '--no-progress']) == 0
    monkeypatch.setattr(secondary_module, 'SecondaryProcessor', Spy)
    # 3 s: the secondary runs but never aligns (exit 4, no output level)
    assert main(['process', str(raw), '--out', str(out), '--quiet']) == 4
    capsys.readouterr()
    (process_config,) = seen
    assert real().config == node_config
    # process differs in its one documented field: the initial position comes from the bag's first
    # fix where no parameter sets it (offline.process.secondary_values)
    assert process_config.initial.lla != node_config.initial.lla
    assert process_config == dataclasses.replace(node_config, initial=dataclasses.replace(
        node_config.initial, lla=process_config.initial.lla))


@pytest.mark.live
def test_simulator_node_simulate_and_bare_simulator_run_one_configuration(tmp_path, monkeypatch, capsys):
    from limu_damping.nodes.rlg_simulator import RlgSimulator
    node_config = _node_attr(RlgSimulator, lambda n: n.sim.config, ['-p', 'duration_s:=2.0'])

    seen = []
    real = sim_module.Simulator

    class Spy(real):
        def __init__(self, config=None, *a, **kw):
            seen.append(config)
            super().__init__(config, *a, **kw)

    monkeypatch.setattr(sim_module, 'Simulator', Spy)
    assert main(['simulate', '--duration', '2', '--out', str(tmp_path / 'bag'), '--no-progress']) == 0
    capsys.readouterr()
    assert seen == [node_config]
    assert dataclasses.replace(real().config, duration_s=2.0) == node_config

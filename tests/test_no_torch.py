"""The controller, the sequencer, the recorder, the hardware and the scanner nodes never
import torch (only the prediction and adaptation nodes and the offline tools need it)."""
import subprocess
import sys

import pytest

NODES = ['waam_controller.geometry_controller', 'waam_controller.build_sequencer',
         'waam_controller.bag_recorder', 'waam_sim_hw.cell_sim', 'waam_sim_hw.robot_streaming',
         'waam_sim_hw.wire_feed_driver', 'waam_sim_hw.power_source',
         'waam_scanner.line_scanner', 'waam_scanner.profile_processor']


@pytest.mark.parametrize('module', NODES)
def test_node_module_does_not_import_torch(module):
    code = f'import sys, {module}; print("torch" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == 'False'


def test_a_running_controller_does_not_import_torch():
    code = ('import sys, rclpy\n'
            'from waam_controller.geometry_controller import GeometryController\n'
            'rclpy.init()\n'
            'node = GeometryController()\n'
            'assert node.loglog is not None\n'
            'node.destroy_node(); rclpy.shutdown()\n'
            'print("torch" in sys.modules)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == 'False'

"""The interface packages are built and installed, and their Python types are the source's.

stable_vf_ros_interfaces (the Execute action) is ours; tf2_msgs is built by .ci/bootstrap only
for the venv (no wheel exists; a ROS install has it).
"""

from __future__ import annotations

import json
import pathlib
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

import pytest
from conftest import REPO_ROOT, install_prefix, ros_env

# rosidl's names (what get_fields_and_field_types() reports) for the .msg/.action field types
ROSIDL_TYPE_OF_FIELD = {'bool': 'boolean', 'float64': 'double', 'string': 'string'}

# (package, interface as `<kind>/<Name>`, its source file, the Python import of its type)
INTERFACES = [
    ('stable_vf_ros_interfaces', 'action/Execute',
     REPO_ROOT / 'stable_vf_ros_interfaces' / 'action' / 'Execute.action',
     'from stable_vf_ros_interfaces.action import Execute as interface'),
    ('tf2_msgs', 'msg/TFMessage', REPO_ROOT / '.ci' / 'tf2_msgs' / 'msg' / 'TFMessage.msg',
     'from tf2_msgs.msg import TFMessage as interface'),
]


def _rosidl_type(field_type: str) -> str:
    """``float64[]`` -> ``sequence<double>``, ``geometry_msgs/Pose`` stays as it is."""
    element = field_type.removesuffix('[]')
    element = ROSIDL_TYPE_OF_FIELD.get(element, element)
    return f'sequence<{element}>' if field_type.endswith('[]') else element


def _declared_fields(source: str) -> list[dict[str, str]]:
    """Field name -> type as written, of each part (goal, result, feedback; one for a .msg)."""
    parts: list[dict[str, str]] = [{}]
    for line in source.splitlines():
        line = line.split('#', 1)[0].strip()
        if line == '---':
            parts.append({})
        elif line:
            field_type, name = line.split()
            parts[-1][name] = field_type
    return parts


def test_declared_fields_parse_the_rosidl_way() -> None:
    parts = _declared_fields('# c\nfloat64[] q  # joint\nbool b\n---\ngeometry_msgs/Pose p\n')
    assert parts == [{'q': 'float64[]', 'b': 'bool'}, {'p': 'geometry_msgs/Pose'}]
    assert [_rosidl_type(t) for t in ('float64[]', 'bool', 'geometry_msgs/Pose')] == [
        'sequence<double>', 'boolean', 'geometry_msgs/Pose']


@pytest.mark.parametrize(('package', 'interface', 'source', 'statement'), INTERFACES,
                         ids=[f'{p}/{i}' for p, i, _, _ in INTERFACES])
def test_interface_package_is_installed_and_indexed(package: str, interface: str,
                                                    source: pathlib.Path, statement: str) -> None:
    prefix = install_prefix() / package
    assert (prefix / 'share' / package / 'package.xml').is_file(), (
        f'{package} is not installed in {install_prefix()}: run .ci/bootstrap')
    index = prefix / 'share' / 'ament_index' / 'resource_index'
    assert (index / 'packages' / package).is_file()
    # what `ros2 interface list` reads
    listed = (index / 'rosidl_interfaces' / package).read_text().split()
    assert f'{interface}.idl' in listed, f'{interface} missing from the {package} index: {listed}'


@pytest.mark.parametrize(('package', 'interface', 'source', 'statement'), INTERFACES,
                         ids=[f'{p}/{i}' for p, i, _, _ in INTERFACES])
def test_installed_python_type_has_the_source_fields(package: str, interface: str,
                                                     source: pathlib.Path, statement: str) -> None:
    # Imported from '/' in a fresh interpreter: the install tree, not the source tree, answers.
    script = textwrap.dedent(f'''
        import json, sys
        {statement}
        parts = ([interface.Goal, interface.Result, interface.Feedback]
                 if hasattr(interface, 'Goal') else [interface])
        print(json.dumps([part.get_fields_and_field_types() for part in parts]))
        print(sys.modules['{package}'].__file__)
    ''')
    result = subprocess.run([sys.executable, '-c', script], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=False, cwd='/')
    assert result.returncode == 0, result.stderr
    fields_line, module_file = result.stdout.splitlines()
    assert module_file.startswith(str(install_prefix() / package)), module_file
    installed = json.loads(fields_line)
    declared = [{name: _rosidl_type(field_type) for name, field_type in part.items()}
                for part in _declared_fields(source.read_text())]
    assert installed == declared, (
        f'the installed {package}/{interface} is stale against {source.name}: rerun .ci/bootstrap')


def test_the_docs_table_of_execute_is_the_action_file() -> None:
    runtime = (REPO_ROOT / 'doc' / 'runtime.md').read_text()
    rows = re.findall(r'^\| (goal|result|feedback) \| `(\w+)` \| `([^`]+)` \|', runtime,
                      flags=re.MULTILINE)
    declared = [(part_name, name, field_type)
                for part_name, part in zip(('goal', 'result', 'feedback'),
                                           _declared_fields(INTERFACES[0][2].read_text()),
                                           strict=True)
                for name, field_type in part.items()]
    assert rows == declared, (
        'doc/runtime.md table of stable_vf_ros_interfaces/action/Execute is stale')


def test_interface_manifests_are_rosidl_interface_packages() -> None:
    for package, _, source, _ in INTERFACES:
        root = ET.parse(source.parent.parent / 'package.xml').getroot()
        assert root.get('format') == '3'
        assert root.findtext('name') == package
        assert root.findtext('export/build_type') == 'ament_cmake'
        assert root.findtext('member_of_group') == 'rosidl_interface_packages'
        assert {e.text for e in root.findall('buildtool_depend')} == {
            'ament_cmake', 'rosidl_default_generators'}
        cmake = (source.parent.parent / 'CMakeLists.txt').read_text()
        assert re.search(rf'project\({package}\)', cmake)
        assert f'"{source.parent.name}/{source.name}"' in cmake

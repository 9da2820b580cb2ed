"""Build script of the pfaco_ros ament_python package."""

from glob import glob
import os
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.install_lib import install_lib

package_name = 'pfaco_ros'


class InstallLibWithKernels(install_lib):
    """Install the modules, then compile the numba kernels into the installed package.

    numba's ``cache=True`` writes the compiled kernels next to the installed sources
    (``core/__pycache__``), so the first start of the node or of ``pfaco_plan`` loads
    them instead of compiling for ~10 s. Runs in a child process that imports the
    installed copy; if it fails (e.g. numba missing at build time), the build goes on
    and the first start compiles instead.
    """

    def run(self):
        super().run()
        code = 'from pfaco_ros.core.warmup import main; main()'
        try:
            subprocess.run([sys.executable, '-c', code], cwd=self.install_dir, check=True,
                           timeout=600)
        except (OSError, subprocess.SubprocessError) as exc:
            print(f'pfaco_ros: kernels not compiled at install time ({exc}); the first '
                  'plan will compile them', file=sys.stderr)


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'config', 'worlds'), glob('config/worlds/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    cmdclass={'install_lib': InstallLibWithKernels},
    maintainer='pfaco_ros maintainers',
    maintainer_email='maintainers@pfaco-ros.org',
    description='PFACO path planner for UAVs as a ROS 2 Jazzy node',
    license='Apache-2.0',
    tests_require=['pytest'],
    # planner_node is a plain script, not an entry point: it takes signals from its first
    # statement on (scripts/planner_node says why).
    scripts=['scripts/planner_node'],
    entry_points={
        'console_scripts': [
            'pfaco_plan = pfaco_ros.plan:main',
            'plan_client = pfaco_ros.client:main',
        ],
    },
)

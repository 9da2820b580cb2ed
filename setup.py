"""Build script of the pfaco_ros ament_python package."""

from glob import glob
import os
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.install_lib import install_lib
from setuptools.command.install_scripts import install_scripts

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


#: planner_node starts with SIGINT and SIGTERM blocked (coreutils' env, 8.31 or newer).
BLOCKING_ENV = ['/usr/bin/env', '-S', '--block-signal=INT,TERM']


class InstallScriptsBlockingSignals(install_scripts):
    """Install the scripts; start planner_node through ``env --block-signal=INT,TERM``.

    A signal sent while the interpreter starts (the ~10-30 ms before any line of the
    script runs) took the default action: SIGTERM killed the node, SIGINT inherited as
    ignored was lost and the node ran on. Blocked from the exec on (env is a small C
    program, then execs Python with the mask), it stays pending until
    ``pfaco_ros.node_process`` has installed its handlers and unblocks it. Kept as
    setuptools wrote it (``#!python -S``) where env cannot block signals or the line
    would pass the kernel's 255-byte limit.
    """

    def run(self):
        super().run()
        for path in self.get_outputs():
            if os.path.basename(path) == 'planner_node':
                self._block_signals(path)

    @staticmethod
    def _block_signals(path):
        with open(path, encoding='utf-8') as f:
            shebang, rest = f.read().split('\n', 1)
        if shebang.startswith('#!' + ' '.join(BLOCKING_ENV)):
            return      # installed before and not copied again (it is newer than the build)
        line = '#!' + ' '.join(BLOCKING_ENV) + ' ' + shebang[2:].strip()
        try:
            usable = subprocess.run(BLOCKING_ENV[:1] + BLOCKING_ENV[2:] + ['true'],
                                    timeout=10).returncode == 0
        except (OSError, subprocess.SubprocessError):
            usable = False
        if not usable or len(line) > 255:
            print(f'pfaco_ros: {path} starts without blocking signals ({line!r} is not '
                  'usable here): a signal in its first milliseconds takes the default '
                  'action', file=sys.stderr)
            return
        with open(path, 'w', encoding='utf-8') as f:
            f.write(line + '\n' + rest)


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
    cmdclass={'install_lib': InstallLibWithKernels,
              'install_scripts': InstallScriptsBlockingSignals},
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

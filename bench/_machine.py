"""The machine a benchmark ran on, the command that ran it, and forked child processes.

Children run one measurement each: OMPL's process-wide seed is set once per run, and
a child's peak memory is its own (:class:`PeakMemory`).
"""

from __future__ import annotations

import importlib.metadata
import multiprocessing
import os
from pathlib import Path
import platform
import resource
import subprocess
import sys
import traceback
from typing import Callable, Dict, Optional

#: The repository (benchmarks run from the source tree with ``PYTHONPATH=.``).
REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------- machine
def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return 'not installed'


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _mem_total() -> str:
    try:
        with open('/proc/meminfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('MemTotal'):
                    return f'{int(line.split()[1]) / 2 ** 20:.1f} GiB'
    except OSError:
        pass
    return 'unknown'


def git_revision() -> str:
    """Return the commit of the repository, marked '+dirty' if pfaco_ros/ has changes."""
    try:
        rev = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', 'pfaco_ros'], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ('+dirty' if dirty else '')
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'


def machine_description() -> Dict[str, str]:
    """Describe this machine and the software versions the numbers depend on."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    try:
        load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    except OSError:
        load = 'unknown'
    return {
        'cpu': _cpu_model(),
        'nproc': f'{usable} usable of {os.cpu_count()}',
        'memory': _mem_total(),
        'load average (1, 5, 15 min) at start': load,
        'os': f'{platform.system()} {platform.release()}',
        'python': platform.python_version(),
        'numpy': _version('numpy'),
        'scipy': _version('scipy'),
        'numba': _version('numba'),
        'python-fcl': _version('python-fcl'),
        'ompl': _version('ompl'),
        'pfaco_ros commit': git_revision(),
    }


def machine_markdown(extra: Optional[Dict[str, str]] = None) -> str:
    """Return the machine description as a markdown list."""
    items = dict(machine_description())
    items.update(extra or {})
    return '## Machine\n\n' + '\n'.join(f'- {k}: {v}' for k, v in items.items())


def command_line() -> str:
    """Return the command that ran this benchmark, for the markdown output."""
    return 'PYTHONPATH=. python3 ' + ' '.join([os.path.relpath(sys.argv[0], REPO)]
                                              + sys.argv[1:])


# ----------------------------------------------------------- child processes
def run_in_child(fn: Callable, *args, timeout: Optional[float] = None, **kwargs):
    """Run ``fn(*args, **kwargs)`` in a forked child process and return its result.

    The child starts with a copy of this process (no pickling of ``fn``), so OMPL's
    process-wide random seed can be set once per run, and the child's peak memory is
    its own. The result must be picklable. Raises RuntimeError with the child's
    traceback if it failed, or if it did not finish within ``timeout`` seconds.
    """
    ctx = multiprocessing.get_context('fork')
    reader, writer = ctx.Pipe(duplex=False)

    def target():
        reader.close()
        try:
            writer.send(('ok', fn(*args, **kwargs)))
        except BaseException:  # noqa: B036 -- report everything to the parent
            writer.send(('error', traceback.format_exc()))
        finally:
            writer.close()

    proc = ctx.Process(target=target, daemon=True)
    proc.start()
    writer.close()
    try:
        if not reader.poll(timeout):
            proc.kill()
            raise RuntimeError(f'child process did not finish within {timeout} s')
        status, value = reader.recv()
    except EOFError:
        status, value = 'error', f'child process died (exit code {proc.exitcode})'
    finally:
        reader.close()
        proc.join()
    if status != 'ok':
        raise RuntimeError(value)
    return value


def reset_peak_rss() -> bool:
    """Reset this process's peak resident set size (Linux ≥ 4.0); return True if it worked."""
    try:
        with open('/proc/self/clear_refs', 'w', encoding='ascii') as stream:
            stream.write('5')
        return True
    except OSError:
        return False


def rss_bytes(field: str = 'VmRSS') -> int:
    """Return the current (``VmRSS``) or peak (``VmHWM``) resident set size [bytes]."""
    try:
        with open('/proc/self/status', encoding='ascii') as stream:
            for line in stream:
                if line.startswith(field + ':'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    # Fallback: ru_maxrss is the peak since the process started [KiB on Linux].
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class PeakMemory:
    """Measure the peak resident memory added by a block of code (in a fresh child).

    Use inside :func:`run_in_child`: the peak is reset on entry, and ``peak`` is the
    highest resident set size reached since then minus the resident size on entry.
    """

    def __enter__(self) -> 'PeakMemory':
        self.reset = reset_peak_rss()
        self.base = rss_bytes('VmRSS')
        self.peak = 0
        return self

    def sample(self) -> int:
        """Return the peak added so far [bytes]."""
        self.peak = max(self.peak, rss_bytes('VmHWM') - self.base)
        return self.peak

    def __exit__(self, *exc) -> None:
        self.sample()

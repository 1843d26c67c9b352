"""Worker threads that run the row bands of a CPU step, with one barrier between dependent phases.

Warp runs a CPU kernel on one core and releases the GIL during the launch, so bands of rows
launched from several threads run in parallel. A step is a short program of phases (the
primitives, the faces, the draining factors, the update, the ghost cells, per stage); a phase
that reads what another band wrote in the phase before needs a meeting of the threads in
between. The solvers avoid most of them: each band computes the faces and draining factors of
one row beyond its shared edges itself (`warpflow.solver.halo_rows`) and fills its own ghost
cells, so the threads meet once per Runge-Kutta stage (and the clock, run by the calling thread
alone before the workers are woken, costs no meeting). Handing each phase to a
thread pool cost about 90 us per phase on the 2-core machine (a future's round trip), more than
a third of a small kernel; here each worker gets the whole step at once and the threads meet at
a barrier instead: ``pthread_barrier_wait`` through ctypes (about 30 us, the GIL released while
waiting), or ``threading.Barrier`` where the C library has none (macOS, Windows).

The partition into bands never changes a result: every update writes only its own cells (and
its own reduction slot), and the rows two bands both compute (faces, draining factors,
primitives at a shared edge) get the same values from the same inputs, see
`warpflow.solver.SinglePhaseSolver._bands` and `warpflow.solver.halo_rows`.
"""

from __future__ import annotations

import ctypes
import signal
import threading

__all__ = ["BandRunner"]


class _PthreadBarrier:
    """A POSIX barrier for ``parties`` threads (glibc); AttributeError/OSError where unavailable."""

    def __init__(self, parties: int):
        libc = ctypes.CDLL(None)
        self._wait = libc.pthread_barrier_wait
        self._destroy = libc.pthread_barrier_destroy
        self._buffer = ctypes.create_string_buffer(256)  # >= sizeof(pthread_barrier_t) (32 on x86-64)
        if libc.pthread_barrier_init(self._buffer, None, parties) != 0:
            raise OSError("pthread_barrier_init failed")

    def wait(self):
        self._wait(self._buffer)

    def close(self):
        self._destroy(self._buffer)


#: Signals held back while a step's program runs: a KeyboardInterrupt raised between two
#: barriers would leave the workers waiting at a meeting the caller never reaches, and the next
#: step would hang; held back, each is raised again (to the handler of the moment) once the
#: step is complete, a few milliseconds later.
_DEFERRED = (signal.SIGINT, signal.SIGTERM)


def _barrier(parties: int):
    try:
        return _PthreadBarrier(parties)
    except (AttributeError, OSError):
        return threading.Barrier(parties)


class BandRunner:
    """``workers`` threads that, with the calling thread, run the bands of a program.

    A program is a list of segments; segment s is a list over bands of the recorded launches
    (`warp.Launch`) that band runs in order; band 0 runs on the calling thread, band k on worker
    k. All threads meet at a barrier between segments, so a segment sees everything the earlier
    ones wrote. The runner holds no reference to its solver (it can be collected; `close` ends
    the threads)."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._barrier = _barrier(self.workers + 1)
        self._program = None
        self._errors: list[BaseException] = []
        self._closed = False
        self._threads = [threading.Thread(target=self._work, args=(k,), name=f"warpflow-band-{k}", daemon=True)
                         for k in range(1, self.workers + 1)]
        for t in self._threads:
            t.start()

    def _run_band(self, segment, band: int):
        if band < len(segment):
            for command in segment[band]:
                command.launch()

    def _take_part(self, program, band: int):
        """Band ``band``'s launches of every segment, meeting the others between segments; after
        an error the band stops launching but keeps meeting them to the end. Returns the error."""
        error = None
        for s, segment in enumerate(program):
            if s:
                self._barrier.wait()
            if error is None:
                try:
                    self._run_band(segment, band)
                except BaseException as e:
                    error = e
        return error

    def _work(self, band: int):
        wait = self._barrier.wait
        while True:
            wait()  # the program is set
            program = self._program
            if program is None:
                return
            error = self._take_part(program, band)
            if error is not None:  # the caller raises it
                self._errors.append(error)
            wait()  # done

    def run(self, program) -> None:
        """Run ``program`` (see the class); raises the first error of any band afterwards."""
        if self._closed:
            raise RuntimeError("BandRunner.run after close")
        if all(len(segment) <= 1 for segment in program):
            for segment in program:  # one band everywhere: no thread to meet
                self._run_band(segment, 0)
            return
        if len(program[0]) == 1:
            # a first segment of band 0 alone (the clock) runs before the threads are woken:
            # the meeting that hands them the program is the one after it (some later segment
            # has several bands, see above)
            self._run_band(program[0], 0)
            program = program[1:]
        wait = self._barrier.wait
        held: list[int] = []
        previous = {}
        if threading.current_thread() is threading.main_thread():  # where Python runs handlers
            previous = {signum: signal.signal(signum, lambda number, frame: held.append(number))
                        for signum in _DEFERRED if signal.getsignal(signum) is not None}  # None: not Python's
        try:
            self._program = program
            wait()
            error = self._take_part(program, 0)
            wait()
            self._program = None
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            for signum in held:  # handled now, after the last meeting, as if it came now
                signal.raise_signal(signum)
        if error is None and self._errors:
            error = self._errors[0]
        self._errors.clear()
        if error is not None:
            raise error

    def close(self) -> None:
        """End the worker threads (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._program = None
        self._barrier.wait()
        for t in self._threads:
            t.join()
        if isinstance(self._barrier, _PthreadBarrier):
            self._barrier.close()


def segments(phases) -> list:
    """The segments of `BandRunner.run` from a step's phases in order: each phase is
    ``(commands, follows)`` with ``commands`` one recorded launch per band (None: the band has
    nothing to do); a phase that ``follows`` joins the segment before it (it reads nothing that
    segment wrote in other bands), and so does a one-band phase after a one-band segment (same
    thread, in order)."""
    program: list[list[list]] = []
    for commands, follows in phases:
        single = len(commands) == 1
        if program and (follows or (single and len(program[-1]) == 1)):
            last = program[-1]
            if len(commands) > len(last):
                last.extend([] for _ in range(len(commands) - len(last)))
            for band, command in enumerate(commands):
                if command is not None:
                    last[band].append(command)
        else:
            program.append([[] if command is None else [command] for command in commands])
    return program

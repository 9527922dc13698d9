"""ISO 15765-2 (ISO-TP) transports of the diagnostic server: kernel sockets or the drain-fed stack.

Both have the same small interface, used once per period by :class:`ecu.diag.EcuDiagnostics`:
:meth:`requests` returns the complete requests received since the last period as
``(payload, functional)``; :meth:`send` queues one response (always on the physical response
ID, also for a functional request); :meth:`process` moves frames; :attr:`idle` tells that every
queued response has left; :meth:`close` releases the sockets.

* :class:`DrainTransport` -- any python-can interface (virtual, pcan, kvaser, the lockstep and
  replay buses): can-isotp's pure-Python :class:`isotp.TransportLayerLogic` (no thread, no
  reader of its own), fed by the ECU's receive drain (:meth:`DrainTransport.on_frame`) -- a
  second reader on the bus would steal the tester's flow-control frames -- and sending through
  the app's own non-blocking send.  One stack for the physical address and one in listen mode
  for the functional address (single frames only, never a flow control).  Transmit frames are
  padded to 8 bytes with 0xCC; the ECU's flow control asks for block size 0, STmin 0.  The
  stack's own N_Bs / N_Cr timers (1 s) run on can-isotp's clock.
* :class:`KernelTransport` -- SocketCAN: two ``CAN_ISOTP`` sockets of the kernel (physical, and
  the functional one in listen mode), received without blocking in the period; responses are
  sent by one sender thread with ``CAN_ISOTP_WAIT_TX_DONE`` (the send returns when the last
  consecutive frame has left or fails, e.g. a flow-control timeout: counted in
  :attr:`send_errors`), so a slow tester never blocks the period.

Frames of the diagnostic IDs never reach the ECU's input receiver (the drain routes them here,
or drops them on SocketCAN, where the kernel's ISO-TP sockets have their own copy).
"""

from __future__ import annotations

import collections
import queue
import socket
import threading
from collections.abc import Callable

import isotp

from ecu.uds.config import UdsAddresses

#: Padding of the transmitted frames (ISO 15765-2 recommends 0xCC).
PADDING = 0xCC
#: Most complete requests accepted per period (the rest wait; a flooding tester cannot starve the core).
MAX_REQUESTS_PER_PERIOD = 8
#: Longest request or response [bytes] (ISO-TP classic CAN limit).
MAX_PDU = 4095
_STACK_PARAMS = {"stmin": 0, "blocksize": 0, "tx_padding": PADDING, "tx_data_min_length": 8,
                 "max_frame_size": MAX_PDU, "rx_flowcontrol_timeout": 1000,
                 "rx_consecutive_frame_timeout": 1000}

#: ``send_frame(frame_id, data) -> bool`` sends one classic CAN frame without blocking.
SendFrame = Callable[[int, bytes], bool]


class DrainTransport:
    """can-isotp's pure-Python stack, fed by the app's drain and sending through the app's bus.

    Parameters
    ----------
    addresses:
        The diagnostic CAN IDs.
    send_frame:
        The app's non-blocking send; a refused frame counts in :attr:`tx_refused` (the stack's
        timers then end the transfer).

    Attributes
    ----------
    errors : int
        Protocol errors reported by the stack (bad sequence number, unexpected frames, timeouts).
    tx_refused : int
        Frames the bus refused.
    """

    def __init__(self, addresses: UdsAddresses, send_frame: SendFrame) -> None:
        self.addresses = addresses
        self._send_frame = send_frame
        self.errors = 0
        self.tx_refused = 0
        self._rx = {addresses.physical_request_id: collections.deque(),
                    addresses.functional_request_id: collections.deque()}
        physical = isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=addresses.physical_request_id,
                                 txid=addresses.response_id)
        functional = isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=addresses.functional_request_id,
                                   txid=addresses.response_id)
        self._physical = isotp.TransportLayerLogic(self._reader(addresses.physical_request_id), self._tx,
                                                   physical, self._error, dict(_STACK_PARAMS))
        self._functional = isotp.TransportLayerLogic(self._reader(addresses.functional_request_id), self._tx,
                                                     functional, self._error,
                                                     {**_STACK_PARAMS, "listen_mode": True})

    def _reader(self, frame_id: int) -> Callable[[float], isotp.CanMessage | None]:
        pending = self._rx[frame_id]

        def rxfn(timeout: float) -> isotp.CanMessage | None:   # never blocks: the drain filled it
            return pending.popleft() if pending else None
        return rxfn

    def _tx(self, message: isotp.CanMessage) -> None:
        if not self._send_frame(message.arbitration_id, bytes(message.data)):
            self.tx_refused += 1

    def _error(self, error: isotp.IsoTpError) -> None:
        self.errors += 1

    def on_frame(self, frame_id: int, data: bytes, is_extended: bool, is_remote: bool, is_fd: bool) -> None:
        """One frame of a request ID from the drain (others are the caller's)."""
        pending = self._rx.get(frame_id)
        if pending is None or is_extended or is_remote or is_fd or len(pending) > 4 * MAX_PDU:
            self.errors += 1
            return
        pending.append(isotp.CanMessage(arbitration_id=frame_id, dlc=len(data), data=bytes(data)))

    def process(self) -> None:
        """Run both stacks over the frames drained this period; send what is due (a stack with
        nothing received, nothing to send and no transfer under way is skipped: its
        ``process`` would do nothing but cost ~20 µs)."""
        for stack, frame_id in ((self._physical, self.addresses.physical_request_id),
                                (self._functional, self.addresses.functional_request_id)):
            if self._rx[frame_id] or stack.transmitting() or stack.is_rx_active():
                stack.process()

    def requests(self) -> list[tuple[bytes, bool]]:
        """The complete requests received (at most :data:`MAX_REQUESTS_PER_PERIOD`)."""
        out: list[tuple[bytes, bool]] = []
        for stack, functional in ((self._physical, False), (self._functional, True)):
            while len(out) < MAX_REQUESTS_PER_PERIOD and (payload := stack.recv()) is not None:
                out.append((bytes(payload), functional))
        return out

    def send(self, response: bytes) -> None:
        """Queue one response on the physical response ID (sent by :meth:`process`)."""
        self._physical.send(bytes(response))
        self._physical.process(do_rx=False)

    @property
    def idle(self) -> bool:
        """No response queued or in transfer."""
        return not self._physical.transmitting()

    def close(self) -> None:
        """Nothing to release."""


class KernelTransport:
    """The kernel's ``CAN_ISOTP`` sockets on a SocketCAN interface (module docstring).

    Parameters
    ----------
    channel:
        The SocketCAN interface, e.g. ``vcan0``.
    addresses:
        The diagnostic CAN IDs.

    Attributes
    ----------
    errors : int
        Receive errors reported by the sockets (e.g. a consecutive-frame timeout).
    send_errors : int
        Responses whose transfer failed (flow-control timeout, link down).

    Raises
    ------
    OSError
        The sockets cannot be created or bound (no ``can_isotp`` module, no interface).
    """

    def __init__(self, channel: str, addresses: UdsAddresses) -> None:
        self.addresses = addresses
        self.errors = 0
        self.send_errors = 0
        self._physical = self._open(channel, addresses.physical_request_id, addresses.response_id, False)
        try:
            self._functional = self._open(channel, addresses.functional_request_id, addresses.response_id, True)
        except OSError:
            self._physical.close()
            raise
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._in_flight = 0
        self._lock = threading.Lock()
        self._sender = threading.Thread(target=self._send_loop, name="uds-isotp-tx", daemon=True)
        self._sender.start()

    @staticmethod
    def _open(channel: str, rxid: int, txid: int, listen: bool) -> isotp.socket:
        sock = isotp.socket()
        flags = isotp.socket.flags.WAIT_TX_DONE | (isotp.socket.flags.LISTEN_MODE if listen else 0)
        sock.set_opts(optflag=flags, txpad=PADDING)
        sock.set_fc_opts(bs=0, stmin=0)
        sock.bind(channel, isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=rxid, txid=txid))
        return sock            # blocking (the sender thread); the period reads with MSG_DONTWAIT

    def on_frame(self, frame_id: int, data: bytes, is_extended: bool, is_remote: bool, is_fd: bool) -> None:
        """The raw copy the drain saw: the kernel's sockets have theirs, nothing to do."""

    def process(self) -> None:
        """Nothing: the kernel moves the frames."""

    def requests(self) -> list[tuple[bytes, bool]]:
        """The complete requests the kernel reassembled (non-blocking reads)."""
        out: list[tuple[bytes, bool]] = []
        for sock, functional in ((self._physical, False), (self._functional, True)):
            while len(out) < MAX_REQUESTS_PER_PERIOD:
                try:
                    payload = sock.real_socket().recv(MAX_PDU, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break
                except OSError:            # e.g. ECOMM: a request's consecutive frames timed out
                    self.errors += 1
                    break
                out.append((bytes(payload), functional))
        return out

    def send(self, response: bytes) -> None:
        """Queue one response for the sender thread."""
        with self._lock:
            self._in_flight += 1
        self._queue.put(bytes(response))

    @property
    def idle(self) -> bool:
        """Every queued response has been sent (or has failed)."""
        with self._lock:
            return self._in_flight == 0

    def _send_loop(self) -> None:
        sock = self._physical.real_socket()
        while (response := self._queue.get()) is not None:
            try:
                sock.send(response)           # WAIT_TX_DONE: returns when the transfer ended
            except OSError:
                with self._lock:
                    self.send_errors += 1
            finally:
                with self._lock:
                    self._in_flight -= 1

    def close(self) -> None:
        """Stop the sender thread (after the queued responses) and close the sockets."""
        self._queue.put(None)
        self._sender.join(timeout=2.0)
        self._physical.close()
        self._functional.close()


def open_transport(bus, addresses: UdsAddresses, send_frame: SendFrame):
    """The transport for ``bus``: :class:`KernelTransport` on SocketCAN (python-can's
    ``socketcan`` interface, whose ``channel`` names the network interface), else
    :class:`DrainTransport` sending through ``send_frame``.

    Raises
    ------
    OSError
        The kernel's ISO-TP sockets cannot be opened on that interface.
    """
    if type(bus).__name__ == "SocketcanBus":
        return KernelTransport(bus.channel, addresses)
    return DrainTransport(addresses, send_frame)

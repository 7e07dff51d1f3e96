# RAPID nut-runner tool board firmware (MicroPython, Seeed XIAO RP2040 + W5500).
# docs/protocols/nutrunner.md. One controlling TCP connection; UDP current stream; the motor stops
# on host silence (watchdog), on disconnect and on stall; the RP2040's hardware watchdog resets a
# hung loop (the pins come up with the motor off).
import machine
import nr_board
import nr_config as cfg
import nr_protocol
import nr_stream
import usocket
import utime


class App:
    def __init__(self, host=None, port=None):
        # motor off before anything else can fail
        self.motor = nr_board.Motor()
        self.sensor = nr_board.CurrentSensor()
        self.wdt = machine.WDT(timeout=cfg.HW_WDT_MS)
        self.nic = nr_board.start_network()
        self.ctl = nr_protocol.Controller(self.motor, utime.ticks_diff)
        self.stream = nr_stream.Streamer()
        self.server = usocket.socket(usocket.AF_INET, usocket.SOCK_STREAM)
        self.server.setsockopt(usocket.SOL_SOCKET, usocket.SO_REUSEADDR, 1)
        addr = usocket.getaddrinfo(host or cfg.TCP_HOST, cfg.TCP_PORT if port is None else port)
        self.server.bind(addr[0][-1])
        self.server.listen(1)
        self.server.setblocking(False)
        self.udp = usocket.socket(usocket.AF_INET, usocket.SOCK_DGRAM)
        self.client = None
        self.peer_ip = None
        self.rx = b""
        self.discarding = False
        self.next_sample_us = utime.ticks_us()
        self.sample_t_us = 0  # board time of the next sample [us], an unbounded int
        self.running = True

    # ---- connection -------------------------------------------------------------------------
    def _drop_client(self):
        if self.client is not None:
            try:
                self.client.close()
            except OSError:
                pass
        self.client = None
        self.rx = b""
        self.discarding = False
        self.ctl.disconnected()

    def _accept(self):
        try:
            sock, addr = self.server.accept()
        except OSError:
            return
        if self.client is not None:  # a new controller replaces the old one
            self._drop_client()
        sock.setblocking(False)
        self.client = sock
        self.peer_ip = addr[0]
        self.ctl.connected(utime.ticks_ms())

    def _send(self, text):
        data = text.encode() + b"\n"
        while data:
            try:
                n = self.client.send(data)
            except OSError as exc:
                if exc.args and exc.args[0] == 11:  # EAGAIN: retry
                    utime.sleep_ms(1)
                    continue
                self._drop_client()
                return
            data = data[n:]

    def _read(self):
        try:
            chunk = self.client.recv(256)
        except OSError as exc:
            if exc.args and exc.args[0] in (11, 110):  # EAGAIN / ETIMEDOUT: nothing yet
                return
            self._drop_client()
            return
        if not chunk:
            self._drop_client()
            return
        self.rx += chunk
        while self.client is not None:
            i = self.rx.find(b"\n")
            if i < 0:
                if len(self.rx) >= cfg.MAX_LINE:
                    if not self.discarding:
                        self._send("ERR SYNTAX line too long (> %d bytes)" % cfg.MAX_LINE)
                    self.discarding = True
                    self.rx = b""
                return
            line = self.rx[:i]
            self.rx = self.rx[i + 1 :]
            if self.discarding:
                self.discarding = False
                continue
            if len(line) + 1 > cfg.MAX_LINE:
                self._send("ERR SYNTAX line too long (> %d bytes)" % cfg.MAX_LINE)
                continue
            reply = self.ctl.handle(line, utime.ticks_ms())
            if self.ctl.stream_changed:
                self.ctl.stream_changed = False
                self.stream.set_rate(self.ctl.stream_hz)
            if reply is not None:
                self._send(reply)

    # ---- sampling ---------------------------------------------------------------------------
    def _sample(self):
        now = utime.ticks_us()
        period = 1000000 // self.ctl.stream_hz
        lag = utime.ticks_diff(now, self.next_sample_us)
        if lag > 200000:  # starved: skip ahead, keeping the board time honest
            self.sample_t_us += lag
            self.next_sample_us = now
        while utime.ticks_diff(now, self.next_sample_us) >= 0:
            amps = self.sensor.read_a()
            t_us = self.sample_t_us
            self.ctl.sample(t_us // 1000, amps)
            data = self.stream.add(t_us, amps, self.ctl.flags())
            if data is not None and self.ctl.stream_port and self.peer_ip:
                try:
                    self.udp.sendto(data, (self.peer_ip, self.ctl.stream_port))
                except OSError:
                    pass
            self.next_sample_us = utime.ticks_add(self.next_sample_us, period)
            self.sample_t_us += period

    # ---- loop -------------------------------------------------------------------------------
    def poll(self):
        self._accept()
        if self.client is not None:
            self._read()
        self.ctl.check(utime.ticks_ms())
        self._sample()
        self.wdt.feed()

    def run(self):
        try:
            while self.running:
                self.poll()
                utime.sleep_ms(1)
        finally:
            self.ctl.motor_off()
            self._drop_client()
            self.server.close()
            self.udp.close()


if __name__ == "__main__":
    App().run()

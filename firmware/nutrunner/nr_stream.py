# Current-stream datagrams (docs/protocols/nutrunner.md, "Current stream").
import struct

MAGIC = b"RNI1"
HEADER = "<4sIIHHBB"


def pack(seq, t_us, dt_us, flags, samples_ma):
    n = len(samples_ma)
    clipped = [max(-32768, min(32767, int(s))) for s in samples_ma]
    head = struct.pack(HEADER, MAGIC, seq & 0xFFFFFFFF, t_us & 0xFFFFFFFF, dt_us, n, flags, 0)
    return head + struct.pack("<%dh" % n, *clipped)


class Streamer:
    """Collects samples; `add` returns a datagram when a block of rate/50 samples is complete."""

    def __init__(self):
        self.seq = 0
        self.hz = 500
        self._block = []
        self._block_seq = 0
        self._block_t = 0

    def set_rate(self, hz):
        self.hz = hz
        self._block = []

    def add(self, t_us, amps, flags):
        if not self._block:
            self._block_seq = self.seq
            self._block_t = t_us
        self._block.append(int(round(amps * 1000)))
        self.seq += 1
        if len(self._block) >= max(1, self.hz // 50):
            data = pack(self._block_seq, self._block_t, int(1000000 // self.hz), flags, self._block)
            self._block = []
            return data
        return None

"""The random numbers of the Rust readers, bit for bit: ``rand_chacha``'s ChaCha8 seeded by
``rand_core``'s ``seed_from_u64`` (PCG32 expansion), ``rand``'s single-sample uniform integer
ranges (widening multiply, one extra draw when biased), and the SplitMix64 stream seeds of
``liquids_data::plan::derive_seed``.

Hand-written because no Python package reproduces these streams; a reader draws a handful of
numbers per item, so plain integers are fast enough.
"""

MASK32 = 0xFFFF_FFFF
MASK64 = 0xFFFF_FFFF_FFFF_FFFF


def derive_seed(seed: int, k: int) -> int:
    """The seed of stream ``k`` of a run seeded ``seed`` (SplitMix64 finaliser)."""
    z = (seed ^ (((k + 1) * 0x9E37_79B9_7F4A_7C15) & MASK64)) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58_476D_1CE4_E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D0_49BB_1331_11EB) & MASK64
    return z ^ (z >> 31)


def _rotl(v: int, c: int) -> int:
    return ((v << c) & MASK32) | (v >> (32 - c))


def _quarter(x, a, b, c, d):
    x[a] = (x[a] + x[b]) & MASK32
    x[d] = _rotl(x[d] ^ x[a], 16)
    x[c] = (x[c] + x[d]) & MASK32
    x[b] = _rotl(x[b] ^ x[c], 12)
    x[a] = (x[a] + x[b]) & MASK32
    x[d] = _rotl(x[d] ^ x[a], 8)
    x[c] = (x[c] + x[d]) & MASK32
    x[b] = _rotl(x[b] ^ x[c], 7)


class ChaCha8:
    """``rand_chacha::ChaCha8Rng``: 8 rounds, 256-bit key, 64-bit block counter from 0, stream
    0; 32-bit words in block order, a 64-bit draw taking the low word first."""

    _CONST = (0x6170_7865, 0x3320_646E, 0x7962_2D32, 0x6B20_6574)

    def __init__(self, key: bytes):
        if len(key) != 32:
            raise ValueError("a ChaCha key is 32 bytes")
        self._key = [int.from_bytes(key[i : i + 4], "little") for i in range(0, 32, 4)]
        self._counter = 0
        self._words = []
        self._index = 0

    @classmethod
    def seed_from_u64(cls, state: int) -> "ChaCha8":
        """``SeedableRng::seed_from_u64``: the key from eight PCG32 outputs."""
        key = bytearray()
        state &= MASK64
        for _ in range(8):
            state = (state * 6364136223846793005 + 11634580027462260723) & MASK64
            xorshifted = (((state >> 18) ^ state) >> 27) & MASK32
            rot = state >> 59
            x = ((xorshifted >> rot) | (xorshifted << ((32 - rot) & 31))) & MASK32
            key += x.to_bytes(4, "little")
        return cls(bytes(key))

    def _block(self):
        c = self._counter
        init = list(self._CONST) + self._key + [c & MASK32, c >> 32, 0, 0]
        x = init[:]
        for _ in range(4):  # 8 rounds: 4 double rounds
            _quarter(x, 0, 4, 8, 12)
            _quarter(x, 1, 5, 9, 13)
            _quarter(x, 2, 6, 10, 14)
            _quarter(x, 3, 7, 11, 15)
            _quarter(x, 0, 5, 10, 15)
            _quarter(x, 1, 6, 11, 12)
            _quarter(x, 2, 7, 8, 13)
            _quarter(x, 3, 4, 9, 14)
        self._counter = (c + 1) & MASK64
        self._words = [(a + b) & MASK32 for a, b in zip(x, init)]
        self._index = 0

    def next_u32(self) -> int:
        if self._index >= len(self._words):
            self._block()
        v = self._words[self._index]
        self._index += 1
        return v

    def next_u64(self) -> int:
        lo = self.next_u32()
        return lo | (self.next_u32() << 32)

    def below_u32(self, n: int) -> int:
        """``rng.random_range(0..n)`` for ``u32``."""
        return self._inclusive(n, 32, self.next_u32)

    def range_i64(self, low: int, high: int) -> int:
        """``rng.random_range(low..=high)`` for ``i64``."""
        return low + self._inclusive(high - low + 1, 64, self.next_u64)

    def _inclusive(self, span: int, bits: int, draw) -> int:
        if span <= 0:
            raise ValueError("empty range")
        mask = (1 << bits) - 1
        if span > mask:
            return draw()
        m = draw() * span
        result, lo = m >> bits, m & mask
        if lo > ((-span) & mask):
            new_hi = (draw() * span) >> bits
            result += (lo + new_hi) > mask
        return result

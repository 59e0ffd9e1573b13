"""SecurityAccess 0x27 level 1: the seed -> key algorithm, the seed source and the attempt counter.

Both sides use this module: the ECU (``firmware_model.uds_server``) to check a
key, the tester (``hil.tester``) to compute it. The algorithm is
deliberately simple and public -- it stands in for an OEM secret, it does not
protect anything (anyone who reads this file computes every key: what SecurityAccess
guards here is an emulator's flash against an *accidental* download, not against an
attacker)::

    key = (rotl32(seed XOR 0x5EC0DE01, 7) + 0x1F2E3D4C) mod 2**32

seed and key travel as 4 bytes, big-endian. Example: seed ``12 34 56 78`` ->
key ``99 72 79 F2``.

ISO 14229-1 behaviour of the ECU side (:class:`SecurityAccess`):

- requestSeed (0x01) while locked sends a fresh non-zero seed -- from :mod:`secrets` by
  default (:func:`secret_seed`), so seeds do not repeat across resets and restarts and a key
  sniffed once does not answer a later seed; :class:`XorShift32` is the reproducible source
  for tests (``rover firmware run --seed-source xorshift:N``); :class:`DrbgSeedSource` is the
  compiled firmware's source (``drbg:KEY[:COUNTER]``, see below). While unlocked it sends the
  all-zero seed.
- sendKey (0x02) must answer the last seed sent (else requestSequenceError
  0x24); a seed is good for one key only.
- a wrong key is invalidKey 0x35; the ``max_attempts``-th wrong key in a row is
  exceededNumberOfAttempts 0x36 and starts the delay; during the delay every
  requestSeed / sendKey is requiredTimeDelayNotExpired 0x37. When the delay has
  passed one more attempt is allowed (a wrong key then restarts the delay); a
  correct key clears the counter.
- the attempt counter and the delay survive ECUReset and session changes (a
  reset must not buy a tester fresh attempts); the unlocked state does not. They are
  part of the flash (:meth:`SecurityAccess.persistent` / :meth:`SecurityAccess.restore`):
  ``hil.flash_file`` keeps them with the active image across restarts of the firmware process.

The compiled ECU (``firmware/c/rfw_security.c``) runs on a board without a TRNG, so its seeds come from
a DRBG: a provisioned random 128-bit key in the flash image and a persistent 32-bit counter, seed number
``c`` = the low 32 bits of SipHash-2-4(key, ``c`` as 4 bytes little-endian), counter incremented (and
written back to flash) for every seed. SipHash-2-4 is a PRF (Aumasson & Bernstein, 2012) and a PRF
in counter mode is a standard DRBG construction (as NIST SP 800-108's KDF in counter mode): without the
key a seed cannot be told from random or predicted from earlier ones, and the flash counter means a
restart never replays a seed. :class:`DrbgSeedSource` is the same generator, so the Python server and the
C one hand out equal seeds. A real MCU would seed (or replace) it from its TRNG.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable

from udsoncan.ResponseCode import ResponseCode

from firmware_model.errors import CheckFailedError
from firmware_model.spec import UDS_SECURITY_DELAY_S, UDS_SECURITY_MAX_ATTEMPTS

KEY_XOR = 0x5EC0DE01  #: seed is XORed with this first
KEY_ROTATE = 7  #: then rotated left by this many bits
KEY_ADD = 0x1F2E3D4C  #: then this is added modulo 2**32
SEED_BYTES = 4
MASK32 = 0xFFFFFFFF


class NrcError(CheckFailedError):
    """A request the ECU refuses with ISO 14229 negative response code ``code``."""

    def __init__(self, code: int, reason: str = "") -> None:
        super().__init__(reason or ResponseCode.get_name(code))
        self.code = code
        self.reason = reason


def rotl32(x: int, n: int) -> int:
    """Rotate a 32-bit word left by ``n`` bits."""
    x &= MASK32
    n %= 32
    return ((x << n) | (x >> (32 - n))) & MASK32


def compute_key(seed: int) -> int:
    """The level-1 key for ``seed`` (both 32-bit unsigned integers)."""
    return (rotl32(seed ^ KEY_XOR, KEY_ROTATE) + KEY_ADD) & MASK32


def key_for_seed(seed: bytes) -> bytes:
    """4-byte big-endian seed -> 4-byte big-endian key."""
    if len(seed) != SEED_BYTES:
        raise ValueError(f"a seed is {SEED_BYTES} bytes, got {len(seed)}")
    return compute_key(int.from_bytes(seed, "big")).to_bytes(SEED_BYTES, "big")


def udsoncan_security_algo(level: int, seed: bytes, params: object = None) -> bytes:
    """The key function in the form udsoncan's ``security_algo`` client setting expects."""
    return key_for_seed(bytes(seed))


def secret_seed() -> int:
    """The default seed source: 32 bits from the operating system's CSPRNG."""
    return secrets.randbits(32)


def parse_seed_source(spec: str) -> Callable[[], int]:
    """``secrets`` (the default), ``xorshift[:STATE]`` (reproducible, for tests) or
    ``drbg:KEY[:COUNTER]`` (the compiled firmware's DRBG: KEY 32 hex digits) -> a seed source;
    ValueError for anything else."""
    if spec == "secrets":
        return secret_seed
    name, _, state = spec.partition(":")
    if name == "xorshift":
        try:
            return XorShift32(int(state, 0)) if state else XorShift32()
        except ValueError:
            pass
    if name == "drbg":
        key, _, counter = state.partition(":")
        try:
            return DrbgSeedSource(bytes.fromhex(key), int(counter, 0) if counter else 0)
        except ValueError:
            pass
    raise ValueError(f"seed source {spec!r}: use 'secrets', 'xorshift[:STATE]' or 'drbg:KEY[:COUNTER]'")


MASK64 = (1 << 64) - 1
DRBG_KEY_BYTES = 16  #: SipHash-2-4 key: provisioned into the flash image by the bench


def _rotl64(x: int, n: int) -> int:
    return ((x << n) | (x >> (64 - n))) & MASK64


def siphash24(key: bytes, message: bytes) -> int:
    """SipHash-2-4 of ``message`` under the 16-byte ``key`` (the reference algorithm; 64-bit result)."""
    if len(key) != DRBG_KEY_BYTES:
        raise ValueError(f"a SipHash key is {DRBG_KEY_BYTES} bytes, got {len(key)}")
    k0, k1 = int.from_bytes(key[:8], "little"), int.from_bytes(key[8:], "little")
    v = [k0 ^ 0x736F6D6570736575, k1 ^ 0x646F72616E646F6D, k0 ^ 0x6C7967656E657261, k1 ^ 0x7465646279746573]

    def rounds(n: int) -> None:
        for _ in range(n):
            v[0] = (v[0] + v[1]) & MASK64
            v[1] = _rotl64(v[1], 13) ^ v[0]
            v[0] = _rotl64(v[0], 32)
            v[2] = (v[2] + v[3]) & MASK64
            v[3] = _rotl64(v[3], 16) ^ v[2]
            v[0] = (v[0] + v[3]) & MASK64
            v[3] = _rotl64(v[3], 21) ^ v[0]
            v[2] = (v[2] + v[1]) & MASK64
            v[1] = _rotl64(v[1], 17) ^ v[2]
            v[2] = _rotl64(v[2], 32)

    tail = len(message) % 8
    blocks = [int.from_bytes(message[i : i + 8], "little") for i in range(0, len(message) - tail, 8)]
    blocks.append(((len(message) & 0xFF) << 56) | int.from_bytes(message[len(message) - tail :], "little"))
    for m in blocks:
        v[3] ^= m
        rounds(2)
        v[0] ^= m
    v[2] ^= 0xFF
    rounds(4)
    return v[0] ^ v[1] ^ v[2] ^ v[3]


class DrbgSeedSource:
    """The compiled firmware's seed source: seed number ``counter`` = low 32 bits of SipHash-2-4(key, counter
    as 4 bytes little-endian); ``counter`` (persistent in the flash) counts the seeds handed out."""

    def __init__(self, key: bytes, counter: int = 0) -> None:
        if len(key) != DRBG_KEY_BYTES:
            raise ValueError(f"a DRBG key is {DRBG_KEY_BYTES} bytes ({2 * DRBG_KEY_BYTES} hex digits), got {len(key)}")
        if not 0 <= counter <= MASK32:
            raise ValueError(f"a DRBG counter is 32-bit, got {counter}")
        self.key = bytes(key)
        self.counter = counter

    def __call__(self) -> int:
        seed = siphash24(self.key, self.counter.to_bytes(4, "little")) & MASK32
        self.counter = (self.counter + 1) & MASK32
        return seed


class XorShift32:
    """Deterministic non-zero 32-bit seed source (Marsaglia xorshift32), as a small MCU would have.

    Inject another callable returning ints (e.g. ``lambda: secrets.randbits(32)``) for unpredictable seeds.
    """

    def __init__(self, state: int = 0x2545F491) -> None:
        self.state = (state & MASK32) or 1

    def __call__(self) -> int:
        x = self.state
        x ^= (x << 13) & MASK32
        x ^= x >> 17
        x ^= (x << 5) & MASK32
        self.state = x
        return x


class SecurityAccess:
    """Level-1 SecurityAccess state of the ECU: locked/unlocked, pending seed, attempts, delay."""

    def __init__(
        self,
        seed_source: Callable[[], int] | None = None,
        *,
        max_attempts: int = UDS_SECURITY_MAX_ATTEMPTS,
        delay_s: float = UDS_SECURITY_DELAY_S,
    ) -> None:
        if max_attempts < 1:
            raise ValueError("max_attempts must be >= 1")
        self._seed_source: Callable[[], int] = seed_source if seed_source is not None else secret_seed
        self.max_attempts = max_attempts
        self.delay_s = delay_s
        self.unlocked = False
        self.failed_attempts = 0
        self.delay_until: float | None = None
        self._pending_seed: int | None = None

    def persistent(self, now: float) -> tuple[int, float]:
        """What lives in flash: (wrong keys in a row, seconds of delay left at ``now``)."""
        left = 0.0 if self.delay_until is None else max(0.0, self.delay_until - now)
        return self.failed_attempts, left

    def restore(self, failed_attempts: int, delay_left_s: float, now: float) -> None:
        """Back from flash after a power-on: the attempt counter and what was left of the delay."""
        self.failed_attempts = max(0, min(int(failed_attempts), self.max_attempts))
        left = min(max(0.0, float(delay_left_s)), self.delay_s)
        self.delay_until = now + left if left > 0 else None

    def lock(self) -> None:
        """Relock (session change, S3 timeout, reset); attempts and delay are kept."""
        self.unlocked = False
        self._pending_seed = None

    def _check_delay(self, now: float) -> None:
        if self.delay_until is None:
            return
        if now < self.delay_until:
            raise NrcError(
                ResponseCode.RequiredTimeDelayNotExpired, f"security delay: {self.delay_until - now:.1f} s to go"
            )
        self.delay_until = None
        self.failed_attempts = self.max_attempts - 1  # one more try after the delay

    def request_seed(self, now: float) -> bytes:
        """requestSeed: the 4-byte seed to send (zero when already unlocked)."""
        self._check_delay(now)
        if self.unlocked:
            return bytes(SEED_BYTES)
        seed = (int(self._seed_source()) & MASK32) or 1
        self._pending_seed = seed
        return seed.to_bytes(SEED_BYTES, "big")

    def send_key(self, key: bytes, now: float) -> None:
        """sendKey: unlock, or raise :class:`NrcError` (0x24, 0x35, 0x36, 0x37)."""
        self._check_delay(now)
        if self._pending_seed is None:
            raise NrcError(ResponseCode.RequestSequenceError, "sendKey without a pending requestSeed")
        seed, self._pending_seed = self._pending_seed, None
        if int.from_bytes(key, "big") == compute_key(seed):
            self.unlocked = True
            self.failed_attempts = 0
            return
        self.failed_attempts += 1
        if self.failed_attempts >= self.max_attempts:
            self.delay_until = now + self.delay_s
            raise NrcError(
                ResponseCode.ExceedNumberOfAttempts,
                f"{self.failed_attempts} wrong keys: locked out for {self.delay_s:g} s",
            )
        raise NrcError(ResponseCode.InvalidKey, f"wrong key ({self.failed_attempts} of {self.max_attempts})")

"""The generated C header ``firmware/c/rfw_uds_spec.h``: the UDS server's and ISO-TP's numbers, from the model.

The C UDS server (``c/rfw_uds.c``), its SecurityAccess (``c/rfw_security.c``) and its ISO-TP layer
(``c/rfw_isotp.c``) define no number of their own: the service table (one row per
:data:`firmware_model.uds_server.SERVICES` record: SID, sessions, sub-function, functional, handler), the
DID table (:data:`firmware_model.uds_dids.DIDS`), the NRCs, the timers, the key algorithm's constants and
the ISO-TP parameters of the ECU's can-isotp stack (:data:`bus.isotp_link.ISOTP_PARAMS`) come from here
through :func:`render_header` (the CAN ids from ``rfw_frames.h``, generated from the DBC). The rendered
header is committed; a test fails when it is stale (``rover firmware export-uds`` rewrites it).
"""

from __future__ import annotations

import re
from pathlib import Path

from udsoncan.ResponseCode import ResponseCode as Nrc

from bus.isotp_link import ISOTP_PADDING, ISOTP_PARAMS
from firmware.header import C_DIR
from firmware_model import genome, spec, uds_security
from firmware_model import uds_server as srv
from firmware_model.uds_dids import DIDS

HEADER_NAME = "rfw_uds_spec.h"
HEADER_PATH = C_DIR / HEADER_NAME
US_PER_S = 1_000_000
US_PER_MS = 1_000

#: the NRCs the server sends (udsoncan's names), in code order
NRC_NAMES = (
    "ServiceNotSupported",
    "SubFunctionNotSupported",
    "IncorrectMessageLengthOrInvalidFormat",
    "ConditionsNotCorrect",
    "RequestSequenceError",
    "RequestOutOfRange",
    "SecurityAccessDenied",
    "InvalidKey",
    "ExceedNumberOfAttempts",
    "RequiredTimeDelayNotExpired",
    "TransferDataSuspended",
    "GeneralProgrammingFailure",
    "WrongBlockSequenceCounter",
    "ServiceNotSupportedInActiveSession",
)


def _c_name(text: str) -> str:
    """A C macro name: ``IncorrectMessageLength`` -> ``INCORRECT_MESSAGE_LENGTH``, ``ECU state`` -> ``ECU_STATE``."""
    text = re.sub(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", text)
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").upper()


def _did_length(did_length: int | None) -> int:
    return len(spec.SOFTWARE_VERSION.encode("ascii")) if did_length is None else did_length


def response_max() -> int:
    """The longest response: ReadDataByIdentifier of MAX_DIDS_PER_REQUEST of the longest DID."""
    longest = max(_did_length(d.length) for d in DIDS)
    return 1 + srv.MAX_DIDS_PER_REQUEST * (2 + longest)


def request_keep() -> int:
    """Request bytes the server ever reads: every longer request is refused from its length alone."""
    return max(srv.MAX_BLOCK_LENGTH, 1 + 2 * srv.MAX_DIDS_PER_REQUEST)


def _constants() -> list[tuple[str, int, str]]:
    timing = srv.P2_STAR_SERVER_MAX_MS // 10
    return [
        ("RFW_ISOTP_PADDING", ISOTP_PADDING, "frames are padded to 8 bytes with this"),
        ("RFW_ISOTP_FRAME_LEN", ISOTP_PARAMS["tx_data_min_length"], "bytes of every frame sent"),
        ("RFW_ISOTP_STMIN", ISOTP_PARAMS["stmin"], "STmin the ECU asks for in its flow control"),
        ("RFW_ISOTP_BLOCKSIZE", ISOTP_PARAMS["blocksize"], "BS the ECU asks for (0: no limit)"),
        ("RFW_ISOTP_N_BS_US", ISOTP_PARAMS["rx_flowcontrol_timeout"] * US_PER_MS, "N_Bs: FF/last CF -> FC"),
        ("RFW_ISOTP_N_CR_US", ISOTP_PARAMS["rx_consecutive_frame_timeout"] * US_PER_MS, "N_Cr: FC/CF -> next CF"),
        ("RFW_ISOTP_MAX_FRAME", ISOTP_PARAMS["max_frame_size"], "longer first frames get FC overflow"),
        ("RFW_UDS_REQ_KEEP", request_keep(), "request bytes kept (longer ones are refused from their length)"),
        ("RFW_UDS_RESP_MAX", response_max(), "the longest response"),
        ("RFW_UDS_NEGATIVE_RESPONSE", srv.NEGATIVE_RESPONSE, ""),
        ("RFW_UDS_POSITIVE_OFFSET", srv.POSITIVE_OFFSET, ""),
        ("RFW_UDS_SUPPRESS_BIT", srv.SUPPRESS_BIT, "suppressPosRspMsgIndicationBit"),
        ("RFW_UDS_DEFAULT_SESSION", srv.DEFAULT_SESSION, ""),
        ("RFW_UDS_PROGRAMMING_SESSION", srv.PROGRAMMING_SESSION, ""),
        ("RFW_UDS_EXTENDED_SESSION", srv.EXTENDED_SESSION, ""),
        ("RFW_UDS_HARD_RESET", srv.HARD_RESET, ""),
        ("RFW_UDS_ROUTINE_START", srv.ROUTINE_START, ""),
        ("RFW_UDS_ROUTINE_SUB_MAX", max(srv.ROUTINE_SUBFUNCTIONS), "start / stop / requestResults"),
        ("RFW_UDS_ROUTINE_ACTIVATE", spec.UDS_ROUTINE_ACTIVATE, "verify and activate the staged image"),
        ("RFW_UDS_DOWNLOAD_ADDRESS", spec.UDS_DOWNLOAD_ADDRESS, "RequestDownload memoryAddress"),
        ("RFW_UDS_DOWNLOAD_SIZE", genome.IMAGE_SIZE, "RequestDownload memorySize"),
        ("RFW_UDS_MAX_BLOCK_LENGTH", srv.MAX_BLOCK_LENGTH, "SID + counter + data"),
        ("RFW_UDS_MAX_DIDS", srv.MAX_DIDS_PER_REQUEST, "DIDs per ReadDataByIdentifier"),
        ("RFW_UDS_P2_MS", srv.P2_SERVER_MAX_MS, "P2server_max"),
        ("RFW_UDS_P2_STAR_10MS", timing, "P2*server_max in 10 ms"),
        ("RFW_UDS_S3_US", round(spec.UDS_S3_TIMEOUT_S * US_PER_S), "S3server"),
        ("RFW_UDS_TRANSFER_TIMEOUT_US", round(spec.UDS_TRANSFER_TIMEOUT_S * US_PER_S), "download abandoned"),
        ("RFW_UDS_SECURITY_DELAY_US", round(spec.UDS_SECURITY_DELAY_S * US_PER_S), "lock-out"),
        ("RFW_UDS_SECURITY_MAX_ATTEMPTS", spec.UDS_SECURITY_MAX_ATTEMPTS, "wrong keys before NRC 0x36"),
        ("RFW_UDS_REQUEST_SEED", spec.UDS_SECURITY_LEVEL, "SecurityAccess requestSeed of level 1"),
        ("RFW_UDS_SEND_KEY", spec.UDS_SECURITY_LEVEL + 1, "SecurityAccess sendKey of level 1"),
        ("RFW_UDS_SEED_BYTES", uds_security.SEED_BYTES, ""),
        ("RFW_UDS_KEY_XOR", uds_security.KEY_XOR, "key = rotl32(seed ^ XOR, ROTATE) + ADD"),
        ("RFW_UDS_KEY_ROTATE", uds_security.KEY_ROTATE, ""),
        ("RFW_UDS_KEY_ADD", uds_security.KEY_ADD, ""),
        ("RFW_DRBG_KEY_BYTES", uds_security.DRBG_KEY_BYTES, "SipHash-2-4 key of the seed DRBG"),
        ("RFW_UDS_N_SERVICES", len(srv.SERVICES), ""),
        ("RFW_UDS_N_DIDS", len(DIDS), ""),
    ]


def _c_int(value: int) -> str:
    return f"{value:#x}u" if value > 9 else f"{value}u"


def render_header() -> str:
    """The text of ``rfw_uds_spec.h`` as the model defines it today."""
    lines = [
        "/* rfw_uds_spec.h -- GENERATED by `rover firmware export-uds` from firmware_model/uds_server.py,",
        " * uds_dids.py, uds_security.py, spec.py and bus/isotp_link.py. Do not edit: a test",
        " * fails when it is stale. */",
        "#ifndef RFW_UDS_SPEC_H",
        "#define RFW_UDS_SPEC_H",
        "",
    ]
    for name, value, comment in _constants():
        tail = f"  /* {comment} */" if comment else ""
        lines.append(f"#define {name} {_c_int(value)}{tail}")
    lines += ["", f'#define RFW_SOFTWARE_VERSION "{spec.SOFTWARE_VERSION}"', ""]
    lines.append("/* service identifiers (SERVICES) */")
    for service in srv.SERVICES:
        lines.append(f"#define RFW_SID_{_c_name(service.name)} {service.sid:#04x}u")
    lines += ["", "/* negative response codes (udsoncan.ResponseCode names) */"]
    for name in NRC_NAMES:
        lines.append(f"#define RFW_NRC_{_c_name(name)} {getattr(Nrc, name):#04x}u")
    lines += ["", "/* DIDs (uds_dids.DIDS) */"]
    for d in DIDS:
        lines.append(f"#define RFW_DID_{_c_name(d.name)} {d.did:#06x}u")
    lines += [
        "",
        "/* SERVICES, one row each: SID, sessions (bit s = served in session s), sub-function, functional,",
        " * handler (defined in rfw_uds.c) */",
        "#define RFW_UDS_SERVICES_INIT { \\",
    ]
    for i, service in enumerate(srv.SERVICES):
        mask = sum(1 << s for s in service.sessions)
        handler = "uds_" + service.handler.__name__.lstrip("_")
        sep = "," if i + 1 < len(srv.SERVICES) else ""
        lines.append(
            f"    {{{service.sid:#04x}u, {mask:#04x}u, {int(service.subfunction)}u, {int(service.functional)}u, "
            f"{handler}}}{sep} \\"
        )
    silent = ", ".join(f"{code:#04x}u" for code in sorted(srv.FUNCTIONAL_SILENT_NRCS))
    lines += ["}", "", "/* the NRCs never sent to a functional request (FUNCTIONAL_SILENT_NRCS, ISO 14229-1 7.5) */"]
    lines += [f"#define RFW_UDS_N_FUNCTIONAL_SILENT {len(srv.FUNCTIONAL_SILENT_NRCS)}u"]
    lines += [f"#define RFW_UDS_FUNCTIONAL_SILENT_INIT {{{silent}}}"]
    lines += ["", "/* DIDS, one row each: DID, value length (0: the rest), reader (defined in rfw_uds.c) */"]
    lines.append("#define RFW_UDS_DIDS_INIT { \\")
    for i, d in enumerate(DIDS):
        sep = "," if i + 1 < len(DIDS) else ""
        lines.append(f"    {{{d.did:#06x}u, {d.length or 0}u, did_{_c_name(d.name).lower()}}}{sep} \\")
    lines += ["}", "", "#endif /* RFW_UDS_SPEC_H */", ""]
    return "\n".join(lines)


def write_header(path: Path = HEADER_PATH) -> Path:
    """Write the rendered header to ``path`` (default: the committed one)."""
    path.write_text(render_header())
    return path

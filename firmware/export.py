"""``rover firmware export``: the C firmware and one genome as a drop-in for a user's MCU project.

The directory gets the flight sources (``rfw_control.c``, ``rfw_image.c``, the ECU core ``rfw_ecu.c``),
their headers (``rfw.h``, the generated ``rfw_spec.h``, ``rfw_ecu.h``, the generated ``rfw_frames.h``),
the genome's verified image as ``const uint8_t rfw_genome_image[98]`` (``rfw_genome_image.c/.h``),
an example ``main`` and a README saying how to build and use them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from firmware.build import ARM_CPU_FLAGS, FIRMWARE_HEADERS, FIRMWARE_SOURCES, WARNINGS
from firmware.header import C_DIR, render_header
from firmware_model import genome
from firmware_model.spec import SOFTWARE_VERSION

IMAGE_SOURCE, IMAGE_HEADER, EXAMPLE = "rfw_genome_image.c", "rfw_genome_image.h", "example_main.c"

_EXAMPLE = """/* example_main.c -- how the firmware is used: verify the genome into the slots, then one control step
 * per sensory-motor cycle. On the host: cc -std=c99 *.c -o example && ./example (prints the motor words). */
#include <stdio.h>

#include "rfw.h"
#include "rfw_genome_image.h"

int main(void)
{
    static rfw_slots_t slots; /* put it where your project keeps the genome slots */
    rfw_sensor_words_t words = {{0}, {0}, 2048u, 2048u};
    uint16_t motor_q15[RFW_N_OUTPUTS];
    int code;
    rfw_slots_init(&slots);
    (void)rfw_slots_stage(&slots, rfw_genome_image, RFW_IMAGE_SIZE, 0u); /* a UDS download does this blockwise */
    code = rfw_slots_activate(&slots);
    if (code != RFW_VERIFY_OK) {
        printf("image refused: reason %d\\n", code);
        return 1;
    }
    rfw_control_step(&slots.genome, &words, motor_q15);
    printf("speed %u steering %u\\n", (unsigned)motor_q15[0], (unsigned)motor_q15[1]);
    return 0;
}
"""

_README = """# {version}: the evolved rover controller in C

Genome image CRC32 `{crc:08X}` ({size} bytes, verified).

Files: `rfw_control.c` (ground threshold, Q12 inputs, Q14 multiply-accumulate in int32,
sigmoid LUT), `rfw_image.c` (image check: length, magic, version, gene count, CRC32, gene
ranges; the two genome slots), `rfw.h` (API), `rfw_spec.h` (every constant and the LUT,
generated from the Python model), `rfw_genome_image.c/.h` (this genome's image as
`const uint8_t rfw_genome_image[]`), `example_main.c` (usage; uses `printf`, not part of the
firmware), `rfw_ecu.c` / `rfw_ecu.h` (the whole ECU core on CAN: state machine, watchdog, E2E,
motor command and heartbeat; frames from `rfw_frames.h`, generated from the CAN matrix). The
firmware needs only `<stdint.h>` and `<string.h>`: no floating point, no heap,
no globals (you own the `rfw_slots_t`, or the `rfw_ecu_t`).

Build for a Cortex-M4 (add your startup file, linker script and `main`):

    arm-none-eabi-gcc {flags} -O2 -c rfw_control.c rfw_image.c rfw_ecu.c rfw_genome_image.c

Try it on a PC:

    cc -std=c99 -O2 *.c -o example && ./example

Use: `rfw_slots_init`, then `rfw_slots_stage` (each download block) and `rfw_slots_activate`
(returns 0 or the DID 0xF1A3 reason: 1 length, 2 magic, 3 version, 4 crc, 5 gene range);
each 100 ms cycle fill an `rfw_sensor_words_t` (12 uint12 ground counts, 6 lateral bits, uint12
speed and wheel words) and call `rfw_control_step(&slots.genome, &words, motor_q15)`: two
uint16 Q15 words (speed, steering; 16384 = stop / straight), bit-exact with the Python model.
"""


def image_source(image: bytes) -> tuple[str, str]:
    """(``rfw_genome_image.c``, ``rfw_genome_image.h``) holding ``image`` as a const byte array."""
    rows = [", ".join(f"0x{b:02x}" for b in image[i : i + 12]) for i in range(0, len(image), 12)]
    crc = genome.image_crc(image)
    header = (
        f"/* rfw_genome_image.h -- a genome image (CRC32 {crc:08X}), exported by `rover firmware export` */\n"
        "#ifndef RFW_GENOME_IMAGE_H\n#define RFW_GENOME_IMAGE_H\n\n#include <stdint.h>\n\n"
        '#include "rfw_spec.h"\n\n'
        "extern const uint8_t rfw_genome_image[RFW_IMAGE_SIZE];\n\n#endif\n"
    )
    body = ",\n    ".join(rows)
    source = (
        f"/* rfw_genome_image.c -- a genome image (CRC32 {crc:08X}), exported by `rover firmware export` */\n"
        '#include "rfw_genome_image.h"\n\n'
        f"const uint8_t rfw_genome_image[RFW_IMAGE_SIZE] = {{\n    {body},\n}};\n"
    )
    return source, header


def export_project(genes_q14: np.ndarray, out_dir: Path) -> list[Path]:
    """Write the firmware, the genome image and the README into ``out_dir``; returns the files written."""
    image = genome.pack(genes_q14)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name in (*FIRMWARE_SOURCES, *FIRMWARE_HEADERS):
        dst = out_dir / name
        if name == "rfw_spec.h":
            dst.write_text(render_header())
        else:
            shutil.copyfile(C_DIR / name, dst)
        written.append(dst)
    source, header = image_source(image)
    for name, text in ((IMAGE_SOURCE, source), (IMAGE_HEADER, header), (EXAMPLE, _EXAMPLE)):
        (out_dir / name).write_text(text)
        written.append(out_dir / name)
    readme = _README.format(
        version=SOFTWARE_VERSION,
        crc=genome.image_crc(image),
        size=len(image),
        flags=" ".join((*WARNINGS, *ARM_CPU_FLAGS)),
    )
    (out_dir / "README.md").write_text(readme)
    written.append(out_dir / "README.md")
    return written

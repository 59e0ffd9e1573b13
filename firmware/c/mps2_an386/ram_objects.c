/* ram_objects.c -- the ECU's state structs as the board places them (static storage, .bss), compiled alone
 * for the Cortex-M4 so that `arm-none-eabi-nm -S` reads their sizes as the ARM compiler lays them out
 * (firmware/compiled_size.py: the RAM budget). Not linked into any image. */
#include "../rfw_ecu.h"
#include "../rfw_uds.h"

rfw_ecu_t rfw_ram_ecu;
rfw_uds_t rfw_ram_uds;

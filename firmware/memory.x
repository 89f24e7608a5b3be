/* MPS2 AN386 (Cortex-M4), as QEMU's mps2-an386 maps it (hw/arm/mps2.c, and
 * ARM's AN386 application note): code in ZBT SSRAM1, 4 MiB at 0x0000_0000,
 * where the core fetches its vector table at reset; data in ZBT SSRAM2/3,
 * 4 MiB at 0x2000_0000. cortex-m-rt puts the stack at the top of RAM.
 * Both are RAM on the board; FLASH names the region the image is loaded
 * into, as it would be on a part with flash. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

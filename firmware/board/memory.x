/* QEMU mps2-an386 (Cortex-M4F): code memory at 0x0, SRAM at 0x20000000. The machine has
   megabytes of both; the image claims what a small M4F part has, so a size regression shows
   up as a link error rather than passing unnoticed. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}

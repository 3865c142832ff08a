/* QEMU mps2-an386 (Cortex-M4F): code memory at 0x0, SRAM at 0x20000000. The machine has
   megabytes of both; the image claims what a common M4F flight-controller part has (the
   STM32F405: 128 KiB of SRAM at 0x20000000), so a size regression shows up as a link error
   rather than passing unnoticed. RAM was 64K until the estimator: the node (29 KB) is built in
   a stack temporary at boot, which left under 1 KB of the 36.8 KB stack. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

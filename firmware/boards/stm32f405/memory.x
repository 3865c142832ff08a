/* STM32F405xG: 1 MiB flash at 0x08000000, 128 KiB SRAM at 0x20000000 (plus 64 KiB CCM at
   0x10000000 on silicon, which QEMU 7.2's netduinoplus2 lacks: nothing is placed there).
   Flash sectors 10 and 11 (0x080C0000-0x080FFFFF, 2 x 128 KiB) hold the records
   (src/flash.rs), so the image gets sectors 0-9: 768 KiB. Valid on silicon and under QEMU. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 768K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

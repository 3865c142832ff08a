//! The records' flash on silicon: sectors 10 and 11 (128 KiB each, 0x080C_0000 and
//! 0x080E_0000), left out of the image by memory.x. The HAL's `UnlockedFlash` borrows the
//! flash for as long as it is unlocked; this keeps it locked between operations.

use core::ops::Range;
use embedded_storage::nor_flash::{ErrorType, NorFlash, ReadNorFlash};
use stm32f4xx_hal::flash::{Error, FlashExt, LockedFlash};
use stm32f4xx_hal::pac::FLASH;

/// Offsets from the start of flash.
pub const SECTOR_10: Range<u32> = 0x000C_0000..0x000E_0000;
pub const SECTOR_11: Range<u32> = 0x000E_0000..0x0010_0000;

pub struct F405Flash {
    flash: LockedFlash,
}

impl F405Flash {
    pub fn new(flash: FLASH) -> Self {
        F405Flash {
            flash: LockedFlash::new(flash),
        }
    }
}

impl ErrorType for F405Flash {
    type Error = Error;
}

impl ReadNorFlash for F405Flash {
    const READ_SIZE: usize = 1;
    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Error> {
        ReadNorFlash::read(&mut self.flash, offset, bytes)
    }
    fn capacity(&self) -> usize {
        ReadNorFlash::capacity(&self.flash)
    }
}

impl NorFlash for F405Flash {
    const WRITE_SIZE: usize = 1;
    const ERASE_SIZE: usize = 128 * 1024;
    fn erase(&mut self, from: u32, to: u32) -> Result<(), Error> {
        NorFlash::erase(&mut self.flash.unlocked(), from, to)
    }
    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Error> {
        NorFlash::write(&mut self.flash.unlocked(), offset, bytes)
    }
}

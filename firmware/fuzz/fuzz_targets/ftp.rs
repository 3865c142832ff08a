#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| smh_firmware_fuzz::ftp(data));

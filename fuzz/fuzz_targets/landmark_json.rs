//! Landmark file JSON → the 88 landmarks on a fixed 30 × 30 grid mesh (the checks of the
//! indices, and the 20 derived landmarks when the file has no `extra`).
#![no_main]

use std::path::Path;

use faceret::landmarks::{LandmarkFile, LANDMARK_COUNT};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return; // `LandmarkFile::load` refuses what is not UTF-8 before parsing
    };
    let Ok(file) = LandmarkFile::parse(text, Path::new("fuzz.json")) else {
        return;
    };
    let grid: Vec<[f32; 3]> = (0..900)
        .map(|i| [(i % 30) as f32, (i / 30) as f32, ((i * 7) % 5) as f32 * 0.1])
        .collect();
    if let Ok(all) = file.landmarks88(&grid, "fuzz.json") {
        assert_eq!(all.len(), LANDMARK_COUNT);
        assert!(all.iter().all(|&v| (v as usize) < grid.len()));
    }
});

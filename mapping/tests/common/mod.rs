//! Helpers shared by mapping's integration tests.

use std::path::Path;
use std::process::{Command, Output};

/// The inputs of one `mapping map5d` run.
pub struct Map5dFiles<'a> {
    pub ground: &'a Path,
    pub lidar: &'a Path,
    pub machine: &'a Path,
    pub train: &'a Path,
    pub out: &'a Path,
}

/// Runs `mapping map5d` on `f` with the image model `model` and image `image` (classes sand,
/// soil, gravel).
pub fn map5d_with_image(f: &Map5dFiles<'_>, model: &Path, image: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mapping"))
        .args(["map5d", "--ground"])
        .arg(f.ground)
        .arg("--lidar")
        .arg(f.lidar)
        .arg("--machine")
        .arg(f.machine)
        .arg("--train")
        .arg(f.train)
        .arg("--out")
        .arg(f.out)
        .arg("--image-model")
        .arg(model)
        .arg("--image")
        .arg(image)
        .args(["--image-classes", "sand,soil,gravel"])
        .output()
        .expect("run mapping map5d")
}

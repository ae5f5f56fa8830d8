//! `mapping map5d`: the 5D map with material classes (5.3, 6.6).

use super::{read_cloud, read_cloud_i};
use anyhow::{Context, Result};
use mapping::grid::{ElevationGrid, GridSpec};
use std::path::{Path, PathBuf};

/// The arguments of `mapping map5d`.
#[derive(clap::Args, Debug)]
pub struct Map5dArgs {
    /// Ground scan (PCD or PLY), machine frame.
    #[arg(long)]
    pub ground: PathBuf,
    /// LiDAR cloud with intensity (PCD or PLY), already in the machine frame.
    #[arg(long)]
    pub lidar: PathBuf,
    /// Machine log (CSV): t_s, swing_rad, strokes (see `occlusion`), bucket_head_pa,
    /// bucket_rod_pa.
    #[arg(long)]
    pub machine: PathBuf,
    /// Labelled training rows: class plus any of intensity, head_force_n, net_force_n,
    /// depth_m, reflectance (the classifier learns the columns given). Without it, no classes.
    #[arg(long)]
    pub train: Option<PathBuf>,
    /// Output (.ply or .csv).
    #[arg(long)]
    pub out: PathBuf,
    /// The machine file (kinematics, bucket width, LiDAR mount): `--config`.
    #[command(flatten)]
    pub config: process_args::MachineArgs,
    /// Cell size, m.
    #[arg(long, default_value_t = 0.05)]
    pub cell: f32,
    /// Ground level for the digging depth, m (machine frame).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub ground_level: f32,
    /// Machine states either side of the contact the force index is averaged over (0: the
    /// contact's sample alone).
    #[arg(long, default_value_t = mapping::map5d::CONTACT_WINDOW)]
    pub force_window: usize,
    /// Soil image classifier (ONNX, 1×3×224×224 float in, one value per class out); its
    /// class is fused into every cell's. A missing or broken model is reported and the
    /// map is made without it.
    #[arg(long)]
    pub image_model: Option<PathBuf>,
    /// The image model's class names, in its output order.
    #[arg(long, value_delimiter = ',')]
    pub image_classes: Vec<String>,
    /// The image of the dig area: raw little-endian float32, NCHW 1×3×224×224.
    #[arg(long)]
    pub image: Option<PathBuf>,
}

/// `mapping map5d`.
pub fn run(a: Map5dArgs) -> Result<()> {
    let Map5dArgs {
        ground,
        lidar,
        machine,
        train,
        out,
        config,
        cell,
        ground_level,
        force_window,
        image_model,
        image_classes,
        image,
    } = a;
    let evidence = match (image_model, image) {
        (Some(m), Some(i)) => image_evidence(&m, &i, image_classes),
        (None, None) => Ok(None),
        _ => Err("--image-model and --image go together".to_string()),
    };
    map5d(
        &ground,
        &lidar,
        &machine,
        train.as_deref(),
        &out,
        config,
        cell,
        (ground_level, force_window),
        evidence,
    )
}

pub(crate) fn read_classifier(path: &Path) -> Result<mapping::map5d::Classifier> {
    use mapping::map5d::Classifier;
    let t = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let rows = Classifier::read_labelled(&t)
        .with_context(|| format!("{} is not a usable labelled CSV", path.display()))?;
    Classifier::train(&rows).with_context(|| format!("training from {}", path.display()))
}

/// The image classifier's verdict, or why there is none (never fatal: the map goes on).
fn image_evidence(
    model: &Path,
    image: &Path,
    classes: Vec<String>,
) -> std::result::Result<Option<mapping::map5d::ImageEvidence>, String> {
    #[cfg(feature = "onnx")]
    {
        let bytes =
            std::fs::read(model).map_err(|e| format!("image model {}: {e}", model.display()))?;
        let m = mapping::soil_image::SoilImageClassifier::load(&bytes, [1, 3, 224, 224], classes)
            .map_err(|e| format!("image model {}: {e}", model.display()))?;
        let raw = std::fs::read(image).map_err(|e| format!("image {}: {e}", image.display()))?;
        if raw.len() % 4 != 0 {
            return Err(format!(
                "image {}: {} bytes is not a whole number of float32 values",
                image.display(),
                raw.len()
            ));
        }
        let px: Vec<f32> = raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let probs = m
            .classify(&px)
            .map_err(|e| format!("image {}: {e}", image.display()))?;
        Ok(Some(mapping::map5d::ImageEvidence {
            probs,
            classes: m.classes.clone(),
        }))
    }
    #[cfg(not(feature = "onnx"))]
    {
        let _ = (image, classes);
        Err(format!(
            "image model {}: this build has no ONNX runtime (feature `onnx`)",
            model.display()
        ))
    }
}

#[allow(clippy::too_many_arguments)]
fn map5d(
    ground: &Path,
    lidar: &Path,
    machine_csv: &Path,
    train: Option<&Path>,
    out: &Path,
    config: process_args::MachineArgs,
    cell: f32,
    (ground_level, force_window): (f32, usize),
    image: std::result::Result<Option<mapping::map5d::ImageEvidence>, String>,
) -> Result<()> {
    use mapping::map5d::{build, ContactFinder};
    let (image, image_error) = match image {
        Ok(e) => (e, None),
        Err(e) => {
            log::warn!("{e}; the map is made without the image class");
            (None, Some(e))
        }
    };
    let machine = config.load("mapping")?;
    let g = read_cloud(ground)?;
    let l = read_cloud_i(lidar)?.points;
    let text = std::fs::read_to_string(machine_csv)
        .with_context(|| format!("reading {}", machine_csv.display()))?;
    let states = mapping::occlusion::read_machine_log(&text, &machine)
        .with_context(|| format!("{} is not a usable machine log", machine_csv.display()))?;
    let kin = machine_model::kinematics::Kinematics::new(&machine)?;
    let mut finder = ContactFinder::new(
        kin,
        machine.cylinders.as_array()[2],
        ground_level,
        mapping::map5d::CONTACT_LIFT_M,
        force_window,
    );
    let mut contacts = Vec::new();
    for m in &states {
        match finder.push(m) {
            Ok(Some(c)) => contacts.push(c),
            Ok(None) => {}
            Err(e) => log::warn!(
                "machine state at {} ns not usable: {e}",
                m.header.time_of_validity_ns
            ),
        }
    }
    let classifier = train.map(read_classifier).transpose()?;
    let spec = GridSpec::around([g.as_slice()], cell)?;
    let mut grid = ElevationGrid::new(spec);
    grid.insert(&g);
    let mut intensity = mapping::map5d::IntensityGrid::new(spec);
    intensity.insert(&l, Some(&grid), Some(machine.lidar.position_m));
    if intensity.rejected > 0 {
        log::info!(
            "{} of {} LiDAR returns left out of the intensity (off the ground, or outside the ground scan)",
            intensity.rejected,
            l.len()
        );
    }
    let map = build(
        &grid,
        &intensity,
        &contacts,
        machine.geometry.bucket_width_m,
        classifier.as_ref(),
        image.as_ref(),
    );
    let classes = classifier
        .as_ref()
        .map(|c| c.classes.clone())
        .unwrap_or_default();
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "ply" => mapping::map5d::write_ply(&mut f, &map, &classes),
        "csv" => mapping::map5d::write_csv(&mut f, &map, &classes),
        other => anyhow::bail!(
            "{}: unknown output format `{other}` (ply or csv)",
            out.display()
        ),
    }
    .with_context(|| format!("writing {}", out.display()))?;
    let mut per_class = vec![0usize; classes.len()];
    for c in &map {
        if let Some((i, _)) = c.class {
            if let Some(n) = per_class.get_mut(i) {
                *n += 1;
            }
        }
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "cells": map.iter().filter(|c| c.height_m.is_finite()).count(),
            "contacts": contacts,
            "classes": classes,
            "cells_per_class": per_class,
            "image_probs": image.as_ref().map(|i| &i.probs),
            "image_error": image_error,
        }))?
    );
    Ok(())
}

//! Soil image classification (thesis 5.3.3): a user-supplied ONNX image classifier (NCHW
//! float input, 224×224×3 like the thesis' fine-tuned GoogLeNet; one probability or logit per
//! class out) run by `tract-onnx`, a pure-Rust ONNX runtime (no downloaded binary, unlike
//! `ort`), and its class fused into the 5D map's cell probabilities ([`crate::map5d::fuse`]).
//!
//! A missing or corrupt model is an error the caller reports and then goes on without the
//! image class: it never stops the map.

use tract_onnx::prelude::*;

/// Why the image classifier cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ImageModelError {
    /// The model does not load or does not run.
    #[error("ONNX model: {0}")]
    Onnx(String),
    /// An image of the wrong size.
    #[error("image has {got} values, the model takes {want} (1×{c}×{h}×{w}, NCHW float)")]
    Input {
        /// Values given.
        got: usize,
        /// Values wanted.
        want: usize,
        /// Channels.
        c: usize,
        /// Height.
        h: usize,
        /// Width.
        w: usize,
    },
    /// Outputs do not match the class names.
    #[error("the model gives {got} outputs but {want} class names were given")]
    Classes {
        /// Model outputs.
        got: usize,
        /// Names.
        want: usize,
    },
}

fn onnx_err(e: impl std::fmt::Display) -> ImageModelError {
    ImageModelError::Onnx(format!("{e:#}"))
}

/// A loaded classifier.
#[derive(Debug)]
pub struct SoilImageClassifier {
    plan: std::sync::Arc<TypedSimplePlan>,
    shape: [usize; 4],
    /// Class names, in the model's output order.
    pub classes: Vec<String>,
}

impl SoilImageClassifier {
    /// Loads an ONNX model from its bytes, for images of `shape` (N=1, C, H, W) and these
    /// class names.
    pub fn load(
        bytes: &[u8],
        shape: [usize; 4],
        classes: Vec<String>,
    ) -> Result<Self, ImageModelError> {
        let mut r = std::io::Cursor::new(bytes);
        let plan = tract_onnx::onnx()
            .model_for_read(&mut r)
            .map_err(onnx_err)?
            .with_input_fact(0, f32::fact(shape).into())
            .map_err(onnx_err)?
            .into_optimized()
            .map_err(onnx_err)?
            .into_runnable()
            .map_err(onnx_err)?;
        let me = Self {
            plan,
            shape,
            classes,
        };
        // one dry run: a model whose output does not match the names is refused now
        let n = shape.iter().product();
        me.run(&vec![0.0; n])?;
        Ok(me)
    }

    fn run(&self, image: &[f32]) -> Result<Vec<f32>, ImageModelError> {
        let want: usize = self.shape.iter().product();
        if image.len() != want {
            return Err(ImageModelError::Input {
                got: image.len(),
                want,
                c: self.shape[1],
                h: self.shape[2],
                w: self.shape[3],
            });
        }
        let t = tract_ndarray::Array4::from_shape_vec(self.shape, image.to_vec())
            .map_err(onnx_err)?
            .into_tensor();
        let out = self.plan.run(tvec!(t.into())).map_err(onnx_err)?;
        let v: Vec<f32> = out
            .first()
            .ok_or_else(|| onnx_err("no output"))?
            .to_plain_array_view::<f32>()
            .map_err(onnx_err)?
            .iter()
            .copied()
            .collect();
        if v.len() != self.classes.len() {
            return Err(ImageModelError::Classes {
                got: v.len(),
                want: self.classes.len(),
            });
        }
        Ok(v)
    }

    /// Class probabilities of one image (NCHW float values): the model's outputs when they
    /// already are probabilities (non-negative, summing to 1 within 1e-3), else their
    /// softmax (a model that ends in logits).
    pub fn classify(&self, image: &[f32]) -> Result<Vec<f32>, ImageModelError> {
        let v = self.run(image)?;
        let s: f32 = v.iter().sum();
        if v.iter().all(|x| *x >= 0.0) && (s - 1.0).abs() < 1e-3 {
            return Ok(v);
        }
        let top = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = v.iter().map(|x| (x - top).exp()).collect();
        let s: f32 = e.iter().sum();
        Ok(e.iter().map(|x| x / s).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrupt_models_are_refused_with_the_reason() {
        let e = SoilImageClassifier::load(b"not onnx at all", [1, 3, 224, 224], vec!["a".into()])
            .unwrap_err();
        assert!(matches!(e, ImageModelError::Onnx(_)), "{e}");
    }
}

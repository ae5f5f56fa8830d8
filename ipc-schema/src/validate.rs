//! Validation helpers shared by every payload's [`crate::Message::validate`].

/// Why a payload was refused. Each variant names the field, so that a log line tells the
/// engineer which producer to fix.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A count field is larger than the fixed capacity of its array.
    #[error("{field}: count {count} exceeds the capacity {capacity}; the producer must split or thin its data before publishing")]
    CountExceedsCapacity {
        /// Name of the count field.
        field: &'static str,
        /// The count found.
        count: u32,
        /// The array capacity.
        capacity: u32,
    },
    /// A float is NaN or infinite where only finite values are meaningful.
    #[error("{field}[{index}] is not finite (NaN or infinite); fix the producer's arithmetic or sensor decoding")]
    NonFinite {
        /// Name of the field.
        field: &'static str,
        /// Element index (0 for scalars).
        index: u32,
    },
    /// A value is outside its physical range.
    #[error("{field}[{index}] = {value} is outside the physical range {min}..={max}")]
    OutOfRange {
        /// Name of the field.
        field: &'static str,
        /// Element index (0 for scalars).
        index: u32,
        /// The value found.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// An enumerated code is not one of the defined values.
    #[error("{field} has the undefined code {value}")]
    InvalidCode {
        /// Name of the field.
        field: &'static str,
        /// The code found.
        value: u32,
    },
}

/// Rejects NaN and ±inf.
pub fn finite(field: &'static str, index: usize, v: f32) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite {
            field,
            index: index as u32,
        })
    }
}

/// Rejects non-finite values and values outside `min..=max`.
pub fn in_range(
    field: &'static str,
    index: usize,
    v: f32,
    min: f32,
    max: f32,
) -> Result<(), ValidationError> {
    finite(field, index, v)?;
    if v < min || v > max {
        return Err(ValidationError::OutOfRange {
            field,
            index: index as u32,
            value: f64::from(v),
            min: f64::from(min),
            max: f64::from(max),
        });
    }
    Ok(())
}

/// Like [`in_range`] but accepts `+inf` (used for "never", e.g. a time to collision when the
/// object is not closing). NaN and `-inf` are refused.
pub fn in_range_or_inf(
    field: &'static str,
    index: usize,
    v: f32,
    min: f32,
    max: f32,
) -> Result<(), ValidationError> {
    if v == f32::INFINITY {
        Ok(())
    } else {
        in_range(field, index, v, min, max)
    }
}

/// Rejects counts above the capacity.
pub fn count(field: &'static str, count: u32, capacity: usize) -> Result<usize, ValidationError> {
    let n = count as usize;
    if n > capacity {
        Err(ValidationError::CountExceedsCapacity {
            field,
            count,
            capacity: capacity as u32,
        })
    } else {
        Ok(n)
    }
}

/// Rejects an undefined enum code.
pub fn code<T: TryFrom<u8>>(field: &'static str, v: u8) -> Result<T, ValidationError> {
    T::try_from(v).map_err(|_| ValidationError::InvalidCode {
        field,
        value: u32::from(v),
    })
}

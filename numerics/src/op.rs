//! Host-side helpers of custom ops.

use candle_core::{CpuStorage, Layout, WithDType};

/// An error of op `op`, surfaced through candle's error type.
pub fn error(op: &str, message: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::Msg(format!("{op}: {message}"))
}

/// The data of an op's input as one contiguous slice of `T`.
///
/// # Errors
/// Data of another type, or a strided layout, naming the op.
pub fn contiguous<'a, T: WithDType>(
    storage: &'a CpuStorage,
    layout: &Layout,
    op: &str,
) -> candle_core::Result<&'a [T]> {
    let data = storage
        .as_slice::<T>()
        .map_err(|_| error(op, format!("expected {} data", T::DTYPE.as_str())))?;
    let (start, end) = layout
        .contiguous_offsets()
        .ok_or_else(|| error(op, "expected a contiguous tensor"))?;
    Ok(&data[start..end])
}

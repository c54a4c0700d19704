//! A network's weights read back from a checkpoint's named tensors, shape by shape.

use std::collections::HashMap;

use candle_core::{DType, Tensor, Var};

use crate::error::PolicyError;

/// Sets `var` to the tensor `name` of a checkpoint, which must have its shape.
pub(crate) fn load_var(tensors: &HashMap<String, Tensor>, name: &str, var: &Var) -> Result<(), PolicyError> {
    let t = tensors.get(name).ok_or_else(|| PolicyError::Checkpoint(format!("missing tensor `{name}`")))?;
    if t.dims() != var.as_tensor().dims() {
        return Err(PolicyError::Checkpoint(format!(
            "tensor `{name}` has shape {:?}, the model expects {:?}",
            t.dims(),
            var.as_tensor().dims()
        )));
    }
    var.set(&t.to_dtype(DType::F32)?)?;
    Ok(())
}

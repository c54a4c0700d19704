//! A run's outputs as Parquet tables (Apache Arrow's own writer): `metrics.parquet` from
//! `metrics.csv`, `trace.parquet` from `trace.jsonl` and `dataset.parquet` from
//! `human_data.bin`, written beside them, so that pandas, polars or pyarrow read them as they are.
//!
//! - metrics: one column per `metrics.csv` column, in its order; whole numbers as int64, the
//!   rest (ROHE) as float64, an empty cell as null;
//! - trace: one column per key of the trace's lines (`t` int64; `rank`, `human_of` lists of
//!   int64; `mode` a list of strings; `constraint`, `success` lists of booleans);
//! - dataset D: `t`, `robot`, `human`, `observation` and `action` (fixed-size lists of float32),
//!   one row per human-labelled pair in the order they were taken.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{BooleanBuilder, Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{Array, ArrayRef, FixedSizeListArray, Float32Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use pyo3::prelude::*;

use crate::FleetError;

fn fail(path: &Path, reason: impl std::fmt::Display) -> PyErr {
    FleetError::new_err(format!("{}: {reason}", path.display()))
}

/// Writes `batch` to `path` through a temporary file, so that a failed write leaves nothing
/// half-written under the name.
fn write(path: &Path, batch: &RecordBatch) -> PyResult<()> {
    let tmp = path.with_extension("parquet.tmp");
    let file = File::create(&tmp).map_err(|e| fail(&tmp, e))?;
    let mut writer = ArrowWriter::try_new(file, batch.schema(), None).map_err(|e| fail(&tmp, e))?;
    writer.write(batch).map_err(|e| fail(&tmp, e))?;
    writer.close().map_err(|e| fail(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| fail(path, e))
}

/// `metrics.csv` as a record batch.
fn metrics(path: &Path) -> PyResult<RecordBatch> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| fail(path, e))?;
    let header: Vec<String> =
        reader.headers().map_err(|e| fail(path, e))?.iter().map(str::to_owned).collect();
    let mut cells: Vec<Vec<String>> = vec![Vec::new(); header.len()];
    for (k, record) in reader.records().enumerate() {
        let record = record.map_err(|e| fail(path, format!("row {}: {e}", k + 2)))?;
        for (column, value) in cells.iter_mut().zip(record.iter()) {
            column.push(value.to_owned());
        }
    }
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for (name, values) in header.iter().zip(&cells) {
        let whole = values.iter().all(|v| v.is_empty() || v.parse::<i64>().is_ok());
        if whole {
            let mut b = Int64Builder::with_capacity(values.len());
            for v in values {
                b.append_option(v.parse::<i64>().ok());
            }
            columns.push(Arc::new(b.finish()));
            fields.push(Field::new(name, DataType::Int64, true));
        } else {
            let mut b = Float64Builder::with_capacity(values.len());
            for (row, v) in values.iter().enumerate() {
                if v.is_empty() {
                    b.append_null();
                } else {
                    let x = v
                        .parse::<f64>()
                        .map_err(|e| fail(path, format!("row {}, {name}: {v:?}: {e}", row + 2)))?;
                    b.append_value(x);
                }
            }
            columns.push(Arc::new(b.finish()));
            fields.push(Field::new(name, DataType::Float64, true));
        }
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(|e| fail(path, e))
}

/// The type a trace key's values have.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Int,
    Float,
    Bool,
    Text,
    Ints,
    Floats,
    Bools,
    Texts,
}

fn kind_of(value: &serde_json::Value) -> Option<Kind> {
    use serde_json::Value as V;
    Some(match value {
        V::Bool(_) => Kind::Bool,
        V::Number(n) if n.is_i64() || n.is_u64() => Kind::Int,
        V::Number(_) => Kind::Float,
        V::String(_) => Kind::Text,
        V::Array(items) => match items.iter().find_map(kind_of) {
            Some(Kind::Bool) => Kind::Bools,
            Some(Kind::Float) => Kind::Floats,
            Some(Kind::Text) => Kind::Texts,
            _ if items.iter().any(|v| v.as_f64().is_some_and(|x| x.fract() != 0.0)) => Kind::Floats,
            _ => Kind::Ints,
        },
        _ => return None,
    })
}

/// `trace.jsonl` as a record batch: its keys, in the first line's order.
fn trace(path: &Path) -> PyResult<RecordBatch> {
    let text = std::fs::read_to_string(path).map_err(|e| fail(path, e))?;
    let mut lines = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let value: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(line).map_err(|e| fail(path, format!("line {}: {e}", k + 1)))?;
        lines.push(value);
    }
    let keys: Vec<String> = lines.first().map(|l| l.keys().cloned().collect()).unwrap_or_default();
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for key in &keys {
        // A list that is empty in some lines takes its type from the first that is not.
        let mut kind = None;
        for line in &lines {
            if let Some(k) = line.get(key).and_then(kind_of) {
                let settled = !matches!(line.get(key), Some(serde_json::Value::Array(a)) if a.is_empty());
                kind = Some(k);
                if settled {
                    break;
                }
            }
        }
        let values = lines.iter().map(|l| l.get(key));
        let (data_type, column): (DataType, ArrayRef) = match kind.unwrap_or(Kind::Ints) {
            Kind::Int => {
                let mut b = Int64Builder::new();
                values.for_each(|v| b.append_option(v.and_then(|v| v.as_i64())));
                (DataType::Int64, Arc::new(b.finish()))
            }
            Kind::Float => {
                let mut b = Float64Builder::new();
                values.for_each(|v| b.append_option(v.and_then(|v| v.as_f64())));
                (DataType::Float64, Arc::new(b.finish()))
            }
            Kind::Bool => {
                let mut b = BooleanBuilder::new();
                values.for_each(|v| b.append_option(v.and_then(|v| v.as_bool())));
                (DataType::Boolean, Arc::new(b.finish()))
            }
            Kind::Text => {
                let mut b = StringBuilder::new();
                values.for_each(|v| b.append_option(v.and_then(|v| v.as_str())));
                (DataType::Utf8, Arc::new(b.finish()))
            }
            Kind::Ints => {
                let mut b = ListBuilder::new(Int64Builder::new());
                for v in values {
                    match v.and_then(|v| v.as_array()) {
                        Some(items) => {
                            items.iter().for_each(|x| b.values().append_option(x.as_i64()));
                            b.append(true);
                        }
                        None => b.append(false),
                    }
                }
                let array = b.finish();
                (array.data_type().clone(), Arc::new(array))
            }
            Kind::Floats => {
                let mut b = ListBuilder::new(Float64Builder::new());
                for v in values {
                    match v.and_then(|v| v.as_array()) {
                        Some(items) => {
                            items.iter().for_each(|x| b.values().append_option(x.as_f64()));
                            b.append(true);
                        }
                        None => b.append(false),
                    }
                }
                let array = b.finish();
                (array.data_type().clone(), Arc::new(array))
            }
            Kind::Bools => {
                let mut b = ListBuilder::new(BooleanBuilder::new());
                for v in values {
                    match v.and_then(|v| v.as_array()) {
                        Some(items) => {
                            items.iter().for_each(|x| b.values().append_option(x.as_bool()));
                            b.append(true);
                        }
                        None => b.append(false),
                    }
                }
                let array = b.finish();
                (array.data_type().clone(), Arc::new(array))
            }
            Kind::Texts => {
                let mut b = ListBuilder::new(StringBuilder::new());
                for v in values {
                    match v.and_then(|v| v.as_array()) {
                        Some(items) => {
                            items.iter().for_each(|x| b.values().append_option(x.as_str()));
                            b.append(true);
                        }
                        None => b.append(false),
                    }
                }
                let array = b.finish();
                (array.data_type().clone(), Arc::new(array))
            }
        };
        fields.push(Field::new(key, data_type, true));
        columns.push(column);
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(|e| fail(path, e))
}

/// `human_data.bin` (the dataset D) as a record batch.
fn dataset(path: &Path) -> PyResult<RecordBatch> {
    let ((od, ad), pairs) =
        fleet_driver::run::human_log::read_with_dimensions(path).map_err(|e| fail(path, e))?;
    let t = UInt64Array::from_iter_values(pairs.iter().map(|p| p.t));
    let robot = UInt32Array::from_iter_values(pairs.iter().map(|p| p.robot));
    let human = UInt32Array::from_iter_values(pairs.iter().map(|p| p.human));
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    let fixed = |values: Vec<f32>, size: usize| -> PyResult<FixedSizeListArray> {
        let size = i32::try_from(size).map_err(|_| fail(path, "dimension too large"))?;
        FixedSizeListArray::try_new(item.clone(), size, Arc::new(Float32Array::from(values)), None)
            .map_err(|e| fail(path, e))
    };
    let observation = fixed(pairs.iter().flat_map(|p| p.observation.iter().copied()).collect(), od)?;
    let action = fixed(pairs.iter().flat_map(|p| p.action.iter().copied()).collect(), ad)?;
    let schema = Schema::new(vec![
        Field::new("t", DataType::UInt64, false),
        Field::new("robot", DataType::UInt32, false),
        Field::new("human", DataType::UInt32, false),
        Field::new("observation", observation.data_type().clone(), false),
        Field::new("action", action.data_type().clone(), false),
    ]);
    RecordBatch::try_new(
        Arc::new(schema),
        vec![Arc::new(t), Arc::new(robot), Arc::new(human), Arc::new(observation), Arc::new(action)],
    )
    .map_err(|e| fail(path, e))
}

/// Reads one source file into its table.
type Reader = fn(&Path) -> PyResult<RecordBatch>;

/// Writes the Parquet tables of the run in `dir` (those whose source file is there) and returns
/// their paths: `metrics`, `trace` and `dataset`, each beside its source, or in `out`.
#[pyfunction]
#[pyo3(signature = (dir, out=None))]
pub fn export(py: Python<'_>, dir: PathBuf, out: Option<PathBuf>) -> PyResult<Vec<(String, String)>> {
    if !dir.join("metrics.csv").is_file() {
        return Err(fail(&dir, "no metrics.csv here: not a run's directory"));
    }
    py.detach(|| {
        let mut written = Vec::new();
        let sources: [(&str, &str, Reader); 3] = [
            ("metrics", "metrics.csv", metrics),
            ("trace", "trace.jsonl", trace),
            ("dataset", fleet_driver::run::human_log::HUMAN_LOG, dataset),
        ];
        for (name, source, read) in sources {
            let source = dir.join(source);
            if !source.is_file() {
                continue;
            }
            let target = out.as_deref().unwrap_or(&dir).join(format!("{name}.parquet"));
            write(&target, &read(&source)?)?;
            written.push((name.to_owned(), target.display().to_string()));
        }
        Ok(written)
    })
}

//! A small column table written to (and read back from) Apache Parquet through the
//! `parquet` crate's low-level API: just the column kinds a LeRobot dataset uses
//! (integers, floats, booleans, strings, fixed-length float vectors, string lists and
//! Hugging Face `Image` structs), each column nullable as pyarrow writes them, so
//! pyarrow, pandas and Hugging Face `datasets` read the files as if they had written them.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use parquet::basic::{LogicalType, Repetition, Type as Physical};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::record::{Field, Row};
use parquet::schema::types::{Type, TypePtr};

use super::ExportError;

/// One column's values, one entry per row.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    I64(Vec<i64>),
    F32(Vec<f32>),
    Bool(Vec<bool>),
    Str(Vec<String>),
    /// Rows of `width` floats each, flattened (HF `Sequence(float32, length=width)`).
    F32Vec {
        width: usize,
        flat: Vec<f32>,
    },
    /// Rows of `width` doubles each, flattened.
    F64Vec {
        width: usize,
        flat: Vec<f64>,
    },
    /// Rows of strings of any count.
    StrList(Vec<Vec<String>>),
    /// Rows of integers of any count.
    I64List(Vec<Vec<i64>>),
    /// HF `Image()`: the encoded file's bytes and its file name.
    Image(Vec<(Vec<u8>, String)>),
}

impl Values {
    pub fn rows(&self) -> usize {
        match self {
            Values::I64(v) => v.len(),
            Values::F32(v) => v.len(),
            Values::Bool(v) => v.len(),
            Values::Str(v) => v.len(),
            Values::F32Vec { width, flat } => flat.len() / width.max(&1),
            Values::F64Vec { width, flat } => flat.len() / width.max(&1),
            Values::StrList(v) => v.len(),
            Values::I64List(v) => v.len(),
            Values::Image(v) => v.len(),
        }
    }
}

/// Named columns of equal length.
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub columns: Vec<(String, Values)>,
}

impl Table {
    pub fn push(&mut self, name: &str, values: Values) {
        self.columns.push((name.to_string(), values));
    }

    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, v)| v.rows())
    }
}

fn pq_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> ExportError + '_ {
    move |e| ExportError::Parquet {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn optional(
    name: &str,
    physical: Physical,
    logical: Option<LogicalType>,
) -> parquet::errors::Result<TypePtr> {
    Ok(Arc::new(
        Type::primitive_type_builder(name, physical)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(logical)
            .build()?,
    ))
}

/// The three-level list pyarrow writes: `optional group NAME (LIST) { repeated group list
/// { optional T element; } }`.
fn list_of(name: &str, element: TypePtr) -> parquet::errors::Result<TypePtr> {
    let list = Type::group_type_builder("list")
        .with_repetition(Repetition::REPEATED)
        .with_fields(vec![element])
        .build()?;
    Ok(Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(Some(LogicalType::List))
            .with_fields(vec![Arc::new(list)])
            .build()?,
    ))
}

fn column_type(name: &str, values: &Values) -> parquet::errors::Result<TypePtr> {
    let string = || Some(LogicalType::String);
    match values {
        Values::I64(_) => optional(name, Physical::INT64, None),
        Values::F32(_) => optional(name, Physical::FLOAT, None),
        Values::Bool(_) => optional(name, Physical::BOOLEAN, None),
        Values::Str(_) => optional(name, Physical::BYTE_ARRAY, string()),
        Values::F32Vec { .. } => list_of(name, optional("element", Physical::FLOAT, None)?),
        Values::F64Vec { .. } => list_of(name, optional("element", Physical::DOUBLE, None)?),
        Values::StrList(_) => list_of(name, optional("element", Physical::BYTE_ARRAY, string())?),
        Values::I64List(_) => list_of(name, optional("element", Physical::INT64, None)?),
        Values::Image(_) => Ok(Arc::new(
            Type::group_type_builder(name)
                .with_repetition(Repetition::OPTIONAL)
                .with_fields(vec![
                    optional("bytes", Physical::BYTE_ARRAY, None)?,
                    optional("path", Physical::BYTE_ARRAY, string())?,
                ])
                .build()?,
        )),
    }
}

/// Definition and repetition levels of a list column whose rows have these lengths (every
/// list and element present; an empty list is defined at level 1).
fn list_levels(lengths: impl Iterator<Item = usize>) -> (Vec<i16>, Vec<i16>) {
    let (mut def, mut rep) = (Vec::new(), Vec::new());
    for n in lengths {
        if n == 0 {
            def.push(1);
            rep.push(0);
        }
        for k in 0..n {
            def.push(3);
            rep.push(if k == 0 { 0 } else { 1 });
        }
    }
    (def, rep)
}

/// Writes `table` to `path` (the caller makes it atomic), with `metadata` as the file's
/// key-value metadata (`huggingface`, `pandas`).
pub fn write(path: &Path, table: &Table, metadata: &[(&str, String)]) -> Result<(), ExportError> {
    let err = pq_err(path);
    let fields = table
        .columns
        .iter()
        .map(|(name, v)| column_type(name, v))
        .collect::<parquet::errors::Result<Vec<_>>>()
        .map_err(&err)?;
    let schema = Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .map_err(&err)?,
    );
    let kv = metadata
        .iter()
        .map(|(k, v)| KeyValue::new(k.to_string(), v.clone()))
        .collect();
    let props = Arc::new(
        WriterProperties::builder()
            .set_key_value_metadata(Some(kv))
            .set_created_by(format!("nrvlm-sim {}", env!("CARGO_PKG_VERSION")))
            .build(),
    );
    let file = File::create(path).map_err(nrvlm_core::error::io(path))?;
    let mut writer = SerializedFileWriter::new(file, schema, props).map_err(&err)?;
    let mut group = writer.next_row_group().map_err(&err)?;
    let n = table.rows();
    for (_, values) in &table.columns {
        let ones = vec![1i16; n];
        // Image columns have two leaves; every other kind one.
        if let Values::Image(images) = values {
            let twos = vec![2i16; n];
            let bytes: Vec<ByteArray> = images.iter().map(|(b, _)| ByteArray::from(b.clone())).collect();
            let names: Vec<ByteArray> = images.iter().map(|(_, p)| ByteArray::from(p.as_str())).collect();
            for leaf in [bytes, names] {
                let mut col = group.next_column().map_err(&err)?.expect("a leaf per field");
                col.typed::<ByteArrayType>()
                    .write_batch(&leaf, Some(&twos), None)
                    .map_err(&err)?;
                col.close().map_err(&err)?;
            }
            continue;
        }
        let mut col = group.next_column().map_err(&err)?.expect("a leaf per field");
        match values {
            Values::I64(v) => col.typed::<Int64Type>().write_batch(v, Some(&ones), None),
            Values::F32(v) => col.typed::<FloatType>().write_batch(v, Some(&ones), None),
            Values::Bool(v) => col.typed::<BoolType>().write_batch(v, Some(&ones), None),
            Values::Str(v) => {
                let v: Vec<ByteArray> = v.iter().map(|s| ByteArray::from(s.as_str())).collect();
                col.typed::<ByteArrayType>().write_batch(&v, Some(&ones), None)
            }
            Values::F32Vec { width, flat } => {
                let (def, rep) = list_levels(std::iter::repeat_n(*width, n));
                col.typed::<FloatType>().write_batch(flat, Some(&def), Some(&rep))
            }
            Values::F64Vec { width, flat } => {
                let (def, rep) = list_levels(std::iter::repeat_n(*width, n));
                col.typed::<DoubleType>()
                    .write_batch(flat, Some(&def), Some(&rep))
            }
            Values::StrList(rows) => {
                let (def, rep) = list_levels(rows.iter().map(Vec::len));
                let v: Vec<ByteArray> = rows
                    .iter()
                    .flatten()
                    .map(|s| ByteArray::from(s.as_str()))
                    .collect();
                col.typed::<ByteArrayType>()
                    .write_batch(&v, Some(&def), Some(&rep))
            }
            Values::I64List(rows) => {
                let (def, rep) = list_levels(rows.iter().map(Vec::len));
                let v: Vec<i64> = rows.iter().flatten().copied().collect();
                col.typed::<Int64Type>().write_batch(&v, Some(&def), Some(&rep))
            }
            Values::Image(_) => unreachable!("written above"),
        }
        .map_err(&err)?;
        col.close().map_err(&err)?;
    }
    group.close().map_err(&err)?;
    writer.close().map_err(&err)?;
    Ok(())
}

/// Every row of a parquet file, as `parquet`'s record API gives them.
pub fn read_rows(path: &Path) -> Result<Vec<Row>, ExportError> {
    let err = pq_err(path);
    let file = File::open(path).map_err(nrvlm_core::error::io(path))?;
    let reader = SerializedFileReader::new(file).map_err(&err)?;
    let rows = reader.get_row_iter(None).map_err(&err)?;
    rows.collect::<parquet::errors::Result<Vec<Row>>>().map_err(&err)
}

/// A row's field by name.
pub fn field<'a>(row: &'a Row, name: &str) -> Option<&'a Field> {
    row.get_column_iter()
        .find(|(n, _)| n.as_str() == name)
        .map(|(_, f)| f)
}

/// An integer field's value.
pub fn long(row: &Row, name: &str) -> Option<i64> {
    match field(row, name)? {
        Field::Long(v) => Some(*v),
        Field::Int(v) => Some(i64::from(*v)),
        _ => None,
    }
}

/// A string field's value.
pub fn string(row: &Row, name: &str) -> Option<String> {
    match field(row, name)? {
        Field::Str(s) => Some(s.clone()),
        _ => None,
    }
}

/// An integer list field's values.
pub fn longs(row: &Row, name: &str) -> Option<Vec<i64>> {
    match field(row, name)? {
        Field::ListInternal(list) => list
            .elements()
            .iter()
            .map(|f| match f {
                Field::Long(v) => Some(*v),
                Field::Int(v) => Some(i64::from(*v)),
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

/// A string list field's values.
pub fn strings(row: &Row, name: &str) -> Option<Vec<String>> {
    match field(row, name)? {
        Field::ListInternal(list) => list
            .elements()
            .iter()
            .map(|f| match f {
                Field::Str(s) => Some(s.clone()),
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

/// A float list field's values.
pub fn floats(row: &Row, name: &str) -> Option<Vec<f64>> {
    match field(row, name)? {
        Field::ListInternal(list) => list
            .elements()
            .iter()
            .map(|f| match f {
                Field::Float(v) => Some(f64::from(*v)),
                Field::Double(v) => Some(*v),
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_kind_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let mut t = Table::default();
        t.push("index", Values::I64(vec![0, 1]));
        t.push("timestamp", Values::F32(vec![0.0, 0.05]));
        t.push(
            "observation.state",
            Values::F32Vec {
                width: 2,
                flat: vec![1.0, 2.0, 3.0, 4.0],
            },
        );
        t.push(
            "tasks",
            Values::StrList(vec![vec!["a".into(), "b".into()], vec![]]),
        );
        t.push("task", Values::Str(vec!["x".into(), "y".into()]));
        t.push(
            "image",
            Values::Image(vec![(vec![1, 2], "f0.png".into()), (vec![3], "f1.png".into())]),
        );
        write(&path, &t, &[("k", "v".into())]).unwrap();
        let rows = read_rows(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(long(&rows[1], "index"), Some(1));
        assert_eq!(floats(&rows[1], "observation.state"), Some(vec![3.0, 4.0]));
        assert_eq!(string(&rows[0], "task").as_deref(), Some("x"));
        match field(&rows[1], "tasks") {
            Some(Field::ListInternal(l)) => assert!(l.elements().is_empty()),
            other => panic!("{other:?}"),
        }
        match field(&rows[0], "image") {
            Some(Field::Group(g)) => assert_eq!(string(g, "path").as_deref(), Some("f0.png")),
            other => panic!("{other:?}"),
        }
    }
}

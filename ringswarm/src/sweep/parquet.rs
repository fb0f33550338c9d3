//! `runs.parquet`: the sweep's per-(case, seed) table in Parquet, for pandas, polars, pyarrow
//! and DuckDB. Columns as `runs.csv`: `case` and `seed` (INT64), `label` and each swept key
//! (UTF-8 strings, the value as written in the sweep file), each metric and `wall_s` (DOUBLE,
//! null where a metric does not apply, e.g. no disturbance).
use super::{RunRow, METRICS};
use anyhow::{Context, Result};
use parquet::basic::{LogicalType, Repetition, Type as Physical};
use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use std::path::Path;
use std::sync::Arc;

enum Col {
    Int(Vec<i64>),
    Text(Vec<ByteArray>),
    /// Values of the non-null rows, and a definition level per row (1 = present).
    Real(Vec<f64>, Vec<i16>),
}

/// Writes `rows` (the swept keys `axes`) to `path`.
pub fn write(path: &Path, axes: &[&str], rows: &[RunRow]) -> Result<()> {
    let mut fields = Vec::new();
    let mut cols = Vec::new();
    let prim = |name: &str, t: Physical, rep: Repetition, logical: Option<LogicalType>| {
        Type::primitive_type_builder(name, t)
            .with_repetition(rep)
            .with_logical_type(logical)
            .build()
            .map(Arc::new)
    };
    let text = |s: &str| ByteArray::from(s.trim_matches('"').as_bytes().to_vec());
    fields.push(prim("case", Physical::INT64, Repetition::REQUIRED, None)?);
    cols.push(Col::Int(rows.iter().map(|r| r.case as i64).collect()));
    fields.push(prim(
        "label",
        Physical::BYTE_ARRAY,
        Repetition::REQUIRED,
        Some(LogicalType::String),
    )?);
    cols.push(Col::Text(rows.iter().map(|r| text(&r.label)).collect()));
    fields.push(prim("seed", Physical::INT64, Repetition::REQUIRED, None)?);
    cols.push(Col::Int(rows.iter().map(|r| r.seed as i64).collect()));
    for (i, a) in axes.iter().enumerate() {
        fields.push(prim(
            a,
            Physical::BYTE_ARRAY,
            Repetition::REQUIRED,
            Some(LogicalType::String),
        )?);
        cols.push(Col::Text(
            rows.iter()
                .map(|r| text(r.point.get(i).map_or("", |p| p.1.as_str())))
                .collect(),
        ));
    }
    let reals = METRICS.iter().copied().chain(["wall_s"]);
    for m in reals {
        fields.push(prim(m, Physical::DOUBLE, Repetition::OPTIONAL, None)?);
        let v: Vec<f64> = rows
            .iter()
            .map(|r| if m == "wall_s" { r.wall_s } else { r.metric(m) })
            .collect();
        let def = v.iter().map(|x| i16::from(x.is_finite())).collect();
        cols.push(Col::Real(
            v.into_iter().filter(|x| x.is_finite()).collect(),
            def,
        ));
    }
    let schema = Arc::new(
        Type::group_type_builder("runs")
            .with_fields(fields)
            .build()
            .context("runs.parquet schema")?,
    );
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w =
        SerializedFileWriter::new(file, schema, Arc::new(WriterProperties::builder().build()))?;
    let mut rg = w.next_row_group()?;
    let mut it = cols.iter();
    while let Some(mut col) = rg.next_column()? {
        match it.next() {
            Some(Col::Int(v)) => {
                col.typed::<Int64Type>().write_batch(v, None, None)?;
            }
            Some(Col::Text(v)) => {
                col.typed::<ByteArrayType>().write_batch(v, None, None)?;
            }
            Some(Col::Real(v, def)) => {
                col.typed::<DoubleType>().write_batch(v, Some(def), None)?;
            }
            None => anyhow::bail!("runs.parquet: more columns than values"),
        }
        col.close()?;
    }
    rg.close()?;
    w.close()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::file::reader::{FileReader, SerializedFileReader};

    #[test]
    fn the_table_reads_back_with_its_columns_and_nulls() {
        let row = |case, seed, peak| RunRow {
            case,
            label: format!("control.kp={case}"),
            seed,
            point: vec![("control.kp".into(), format!("{case}"))],
            final_kl: 0.5,
            final_l2: 0.1,
            final_w1: 0.01,
            settling_time: Some(1.5),
            peak_kl_after_disturbance: peak,
            wall_s: 0.2,
            max_command: 0.0,
            saturated_fraction: 0.0,
            kl: Vec::new(),
        };
        let rows = [row(0, 1, None), row(1, 2, Some(0.7))];
        let path =
            std::env::temp_dir().join(format!("ringswarm-runs-{}.parquet", std::process::id()));
        write(&path, &["control.kp"], &rows).expect("write");
        let r = SerializedFileReader::new(std::fs::File::open(&path).expect("open")).expect("read");
        let meta = r.metadata();
        assert_eq!(meta.file_metadata().num_rows(), 2);
        let names: Vec<String> = meta
            .file_metadata()
            .schema_descr()
            .columns()
            .iter()
            .map(|c| c.name().to_string())
            .collect();
        assert_eq!(names[..4], ["case", "label", "seed", "control.kp"]);
        assert!(names.contains(&"peak_kl_after_disturbance".to_string()));
        // the peak column holds one value and one null
        let rg = meta.row_group(0);
        let i = names
            .iter()
            .position(|n| n == "peak_kl_after_disturbance")
            .expect("col");
        let stats = rg.column(i).statistics().expect("statistics");
        assert_eq!(stats.null_count_opt(), Some(1));
        let _ = std::fs::remove_file(&path);
    }
}

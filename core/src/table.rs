//! The embedding table format (see `data/embeddings/README.md`): `rows.tsv`,
//! `vocab.json` and `embeddings.f32`, parsed from their contents.

use serde::Deserialize;

/// Which kind of text a row embeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowKind {
    /// The class name.
    Name,
    /// A synonym of it.
    Synonym,
    /// A caption of one view of an object of the class.
    Description,
}

/// The domain of a class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    /// Household and office objects.
    Indoor,
    /// Animals, plants, vehicles, food, outdoor things.
    Other,
}

/// One object class.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassInfo {
    /// Class name.
    pub name: String,
    /// Its domain.
    pub domain: Domain,
    /// Room (indoor) or kind (other).
    pub category: String,
}

/// One row of the table.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Index of the row's class in [`EmbeddingTable::classes`].
    pub class: usize,
    /// What the text is.
    pub kind: RowKind,
    /// The embedded text.
    pub text: String,
    /// A description that mentions neither the name nor a synonym.
    pub name_free: bool,
}

/// Why a table cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// `vocab.json` is malformed.
    #[error("vocab.json: {0}")]
    Vocab(#[from] serde_json::Error),
    /// A line of `rows.tsv` is malformed.
    #[error("rows.tsv line {line}: {why}")]
    Row {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// `embeddings.f32` does not hold rows × dim floats.
    #[error("embeddings.f32: {got} bytes, expected {expected} ({rows} rows × {dim} × 4)")]
    Embeddings {
        /// Bytes present.
        got: usize,
        /// Bytes expected.
        expected: usize,
        /// Rows.
        rows: usize,
        /// Dimension.
        dim: usize,
    },
}

/// An embedding table: classes, rows and one unit-norm embedding per row.
#[derive(Clone, Debug)]
pub struct EmbeddingTable {
    /// Embedding dimension.
    pub dim: usize,
    /// Classes, in `vocab.json` order.
    pub classes: Vec<ClassInfo>,
    /// Rows, in file order.
    pub rows: Vec<Row>,
    /// `rows × dim`, row-major.
    pub embeddings: Vec<f32>,
}

#[derive(Deserialize)]
struct VocabFile {
    model: VocabModel,
    classes: Vec<VocabClass>,
}

#[derive(Deserialize)]
struct VocabModel {
    dim: usize,
}

#[derive(Deserialize)]
struct VocabClass {
    name: String,
    domain: Domain,
    #[serde(default)]
    category: String,
    #[serde(default)]
    descriptions: Vec<String>,
    #[serde(default)]
    name_free_descriptions: Vec<usize>,
}

impl EmbeddingTable {
    /// Parses a table from the contents of its three files.
    pub fn parse(
        rows_tsv: &str,
        vocab_json: &str,
        embeddings_f32: &[u8],
    ) -> Result<Self, TableError> {
        let vocab: VocabFile = serde_json::from_str(vocab_json)?;
        let by_name: std::collections::HashMap<&str, usize> = vocab
            .classes
            .iter()
            .enumerate()
            .map(|(i, c)| (c.name.as_str(), i))
            .collect();
        let mut rows = Vec::new();
        let mut seen_descriptions = vec![0usize; vocab.classes.len()];
        for (i, line) in rows_tsv.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let err = |why: String| TableError::Row { line: i + 1, why };
            let cols: Vec<&str> = line.splitn(4, '\t').collect();
            let [_, class_name, kind, text] = cols[..] else {
                return Err(err("expected 4 tab-separated columns".into()));
            };
            let class = *by_name
                .get(class_name)
                .ok_or_else(|| err(format!("class {class_name:?} is not in vocab.json")))?;
            let kind = match kind {
                "name" => RowKind::Name,
                "synonym" => RowKind::Synonym,
                "description" => RowKind::Description,
                k => return Err(err(format!("unknown kind {k:?}"))),
            };
            let name_free = kind == RowKind::Description && {
                let j = seen_descriptions[class];
                seen_descriptions[class] += 1;
                vocab.classes[class].name_free_descriptions.contains(&j)
                    && vocab.classes[class]
                        .descriptions
                        .get(j)
                        .is_some_and(|d| d == text)
            };
            rows.push(Row {
                class,
                kind,
                text: text.to_owned(),
                name_free,
            });
        }
        let dim = vocab.model.dim;
        let expected = rows.len() * dim * 4;
        if embeddings_f32.len() != expected {
            return Err(TableError::Embeddings {
                got: embeddings_f32.len(),
                expected,
                rows: rows.len(),
                dim,
            });
        }
        let embeddings = embeddings_f32
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let classes = vocab
            .classes
            .into_iter()
            .map(|c| ClassInfo {
                name: c.name,
                domain: c.domain,
                category: c.category,
            })
            .collect();
        Ok(Self {
            dim,
            classes,
            rows,
            embeddings,
        })
    }

    /// The embedding of row `i`.
    pub fn embedding(&self, i: usize) -> &[f32] {
        &self.embeddings[i * self.dim..(i + 1) * self.dim]
    }

    /// For each class, the index of its name row (None when the table lacks one).
    pub fn name_rows(&self) -> Vec<Option<usize>> {
        let mut out = vec![None; self.classes.len()];
        for (i, r) in self.rows.iter().enumerate() {
            if r.kind == RowKind::Name && out[r.class].is_none() {
                out[r.class] = Some(i);
            }
        }
        out
    }
}

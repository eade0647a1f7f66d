//! The model catalogue: the built-in models, the model files loaded at start
//! and the models registered over the wire, by name, each with its measured
//! time per prediction node (what admission control multiplies).
//!
//! Sessions hold their entry (`Arc`), so removing a registered model never
//! disturbs a session already running on it; an inline model (a create
//! request's own text) never enters the catalogue at all.

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use sac_models::{ModelEntry, Origin};
use sac_proto::codec::{self, Format};
use sac_proto::{ErrorCode, ErrorReply};

use crate::config::ModelsSection;
use crate::convert;

/// What admission assumes for a model it could not measure, ns per node.
const UNMEASURED_NS: f64 = 1_000.0;

#[derive(Debug)]
struct Listed {
    entry: Arc<ModelEntry>,
    node_ns: f64,
    /// The model file of a file or registered model (for recordings).
    text: Option<Arc<str>>,
}

#[derive(Debug)]
struct Inner {
    entries: Vec<Listed>,
    /// The models reply, rebuilt on every change.
    json: Arc<[u8]>,
}

/// The server's models.
#[derive(Debug)]
pub struct Catalogue {
    inner: RwLock<Inner>,
}

/// A model's time per prediction node (ns) on its default preset: the best
/// of a few bare rollouts, about a millisecond in all.
pub fn calibrate(m: &ModelEntry) -> Option<f64> {
    let preset = m.default_preset();
    let mut c = m.controller(&preset).ok()?;
    let nodes = c.work().nodes.max(1) as f64;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let tic = Instant::now();
        c.predict(0.0, &preset.x0, preset.q0).ok()?;
        best = best.min(tic.elapsed().as_nanos() as f64);
    }
    best.is_finite().then_some(best / nodes)
}

/// A model file's compile error as the wire's `bad_model`.
pub fn bad_model(e: &sac_modelfile::ModelError) -> ErrorReply {
    ErrorReply::new(ErrorCode::BadModel, format!("[{}] {e}", e.code()))
}

/// Compiles a model text received over the wire (size-checked first).
pub fn compile_text(text: &str, origin: Origin, max_bytes: usize) -> Result<ModelEntry, ErrorReply> {
    if text.len() > max_bytes {
        return Err(ErrorReply::new(
            ErrorCode::BadModel,
            format!(
                "[too_large] the model text is {} bytes, this server accepts {max_bytes} (models.max_text_bytes)",
                text.len()
            ),
        ));
    }
    sac_modelfile::load(text, origin).map_err(|e| bad_model(&e))
}

/// The model files a list of files and directories names: files as given,
/// directories' `*.json5` in name order.
pub fn model_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("cannot list {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "json5") && f.is_file())
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Loads one model file from disk.
pub fn load_file(path: &Path) -> Result<ModelEntry> {
    load_file_text(path).map(|(entry, _)| entry)
}

/// Loads one model file, keeping its text.
fn load_file_text(path: &Path) -> Result<(ModelEntry, String)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read model file {}", path.display()))?;
    let entry = sac_modelfile::load(&text, Origin::File(path.display().to_string()))
        .map_err(|e| anyhow::anyhow!("model file {}: {e}", path.display()))?;
    Ok((entry, text))
}

impl Catalogue {
    /// The built-in models and the configured files, each calibrated.
    pub fn load(cfg: &ModelsSection) -> Result<Catalogue> {
        let mut entries: Vec<Listed> = Vec::new();
        for m in sac_models::models() {
            entries.push(Listed {
                node_ns: calibrate(m).unwrap_or(UNMEASURED_NS),
                entry: Arc::new(m.clone()),
                text: None,
            });
        }
        for path in model_files(&cfg.files)? {
            let (entry, text) = load_file_text(&path)?;
            if let Some(other) = entries.iter().find(|l| l.entry.info.name == entry.info.name) {
                bail!(
                    "model file {}: the name {:?} is taken ({})",
                    path.display(),
                    entry.info.name,
                    other.entry.origin
                );
            }
            tracing::info!(model = %entry.info.name, file = %path.display(), "model file loaded");
            entries.push(Listed {
                node_ns: calibrate(&entry).unwrap_or(UNMEASURED_NS),
                entry: Arc::new(entry),
                text: Some(Arc::from(text)),
            });
        }
        let json = Self::json_of(&entries);
        Ok(Catalogue {
            inner: RwLock::new(Inner { entries, json }),
        })
    }

    /// The built-in models alone, not calibrated (for the fuzz targets).
    pub fn builtins() -> Catalogue {
        let entries: Vec<Listed> = sac_models::models()
            .iter()
            .map(|m| Listed {
                entry: Arc::new(m.clone()),
                node_ns: UNMEASURED_NS,
                text: None,
            })
            .collect();
        let json = Self::json_of(&entries);
        Catalogue {
            inner: RwLock::new(Inner { entries, json }),
        }
    }

    fn json_of(entries: &[Listed]) -> Arc<[u8]> {
        let list = convert::model_list(entries.iter().map(|l| &*l.entry));
        Arc::from(codec::encode(&list, Format::Json))
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Inner> {
        self.inner.read().unwrap_or_else(|e| e.into_inner())
    }

    /// The model called `name` and its time per node.
    pub fn get(&self, name: &str) -> Option<(Arc<ModelEntry>, f64)> {
        self.read()
            .entries
            .iter()
            .find(|l| l.entry.info.name == name)
            .map(|l| (l.entry.clone(), l.node_ns))
    }

    /// The model file of model `name`, when it was loaded from one or
    /// registered (built-ins have none: their name is enough).
    pub fn text(&self, name: &str) -> Option<Arc<str>> {
        self.read()
            .entries
            .iter()
            .find(|l| l.entry.info.name == name)
            .and_then(|l| l.text.clone())
    }

    /// Every model's name.
    pub fn names(&self) -> Vec<String> {
        self.read().entries.iter().map(|l| l.entry.info.name.clone()).collect()
    }

    /// The models reply (JSON).
    pub fn json(&self) -> Arc<[u8]> {
        self.read().json.clone()
    }

    /// Adds a registered model: refused when the name is taken or the
    /// registry holds `max` registered models already.
    pub fn register(
        &self,
        entry: ModelEntry,
        text: &str,
        node_ns: f64,
        max: usize,
    ) -> Result<Arc<ModelEntry>, ErrorReply> {
        let mut inner = self.inner.write().unwrap_or_else(|e| e.into_inner());
        if let Some(other) = inner.entries.iter().find(|l| l.entry.info.name == entry.info.name) {
            return Err(ErrorReply::new(
                ErrorCode::ModelExists,
                format!(
                    "a model named {:?} already exists ({}); register under another name",
                    entry.info.name, other.entry.origin
                ),
            )
            .with_field("name"));
        }
        let registered = inner
            .entries
            .iter()
            .filter(|l| matches!(l.entry.origin, Origin::Registered(_)))
            .count();
        if registered >= max {
            return Err(ErrorReply::new(
                ErrorCode::OverBudget,
                format!(
                    "this server holds its maximum of {max} registered models (models.max_registered); remove one first"
                ),
            ));
        }
        let entry = Arc::new(entry);
        inner.entries.push(Listed {
            entry: entry.clone(),
            node_ns,
            text: Some(Arc::from(text)),
        });
        inner.json = Self::json_of(&inner.entries);
        Ok(entry)
    }

    /// Removes a registered model (sessions running on it keep it).
    pub fn remove(&self, name: &str) -> Result<Arc<ModelEntry>, ErrorReply> {
        let mut inner = self.inner.write().unwrap_or_else(|e| e.into_inner());
        let Some(i) = inner.entries.iter().position(|l| l.entry.info.name == name) else {
            return Err(
                ErrorReply::new(ErrorCode::UnknownModel, format!("no model named {name:?}")).with_field("name"),
            );
        };
        if !matches!(inner.entries[i].entry.origin, Origin::Registered(_)) {
            return Err(ErrorReply::new(
                ErrorCode::InvalidParams,
                format!(
                    "{name:?} is {}: only models registered over the wire can be removed",
                    inner.entries[i].entry.origin
                ),
            )
            .with_field("name"));
        }
        let gone = inner.entries.remove(i).entry;
        inner.json = Self::json_of(&inner.entries);
        Ok(gone)
    }
}

//! ONNX Runtime sessions for control policies: loaded dynamically from the `onnxruntime`
//! wheel's library, shapes checked against what the policy config expects.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;
use ort::session::Session;
use ort::value::{TensorRef, ValueType};

/// A policy-model problem, naming the file and, where it applies, the tensor.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct ModelFileError {
    pub file: PathBuf,
    pub message: String,
}

/// Where libonnxruntime is: `$ORT_DYLIB_PATH`, else `.deps/onnxruntime/…` of the checkout the
/// executable was built in (found by walking up from the executable, as its rpath does).
pub fn runtime_library() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("ORT_DYLIB_PATH") {
        return Some(PathBuf::from(p));
    }
    let rel = ".deps/onnxruntime/wheel/onnxruntime/capi/libonnxruntime.so";
    let exe = std::env::current_exe().ok()?;
    exe.ancestors()
        .skip(1)
        .take(5)
        .map(|d| d.join(rel))
        .find(|p| p.is_file())
}

/// Loads ONNX Runtime once per process and returns its environment.
pub fn runtime() -> Result<&'static Environment, String> {
    static ENV: OnceLock<Result<Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let lib = runtime_library().ok_or_else(|| {
            "libonnxruntime not found: run scripts/setup.sh (it extracts it into .deps/onnxruntime) or set ORT_DYLIB_PATH".to_string()
        })?;
        let builder = ort::init_from(&lib).map_err(|e| format!("{}: cannot load ONNX Runtime: {e}", lib.display()))?;
        builder.with_name("daji").build().map_err(|e| format!("ONNX Runtime environment: {e}"))
    })
    .as_ref()
    .map_err(Clone::clone)
}

fn shape_of(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { shape, .. } => Some(shape.iter().copied().collect()),
        _ => None,
    }
}

/// A loaded policy network: float tensors of known sizes in and out, by name.
pub struct OnnxPolicy {
    session: Session,
    pub file: PathBuf,
    /// Our inputs in the session's input order: (name, length).
    inputs: Vec<(String, usize)>,
    outputs: Vec<(String, usize)>,
}

impl OnnxPolicy {
    /// Loads `file` and checks that every named input and output is a [1, len] tensor (a
    /// dynamic batch dimension is accepted) and that the model has no other inputs.
    pub fn load(
        file: &Path,
        inputs: &[(&str, usize)],
        outputs: &[(&str, usize)],
    ) -> Result<Self, ModelFileError> {
        let err = |message: String| ModelFileError {
            file: file.to_path_buf(),
            message,
        };
        let env = runtime().map_err(err)?;
        if !file.is_file() {
            return Err(err(
                "ONNX model file not found (run scripts/setup.sh to fetch the pretrained policies)"
                    .into(),
            ));
        }
        let session = Session::builder(env)
            .map_err(|e| e.to_string())
            .and_then(|b| b.with_intra_threads(1).map_err(|e| e.to_string()))
            .and_then(|mut b| b.commit_from_file(file).map_err(|e| e.to_string()))
            .map_err(|e| err(format!("ONNX Runtime cannot load it: {e}")))?;
        let check = |kind: &str,
                     outlets: &[ort::value::Outlet],
                     name: &str,
                     len: usize|
         -> Result<(), ModelFileError> {
            let o = outlets.iter().find(|o| o.name() == name).ok_or_else(|| {
                let names: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
                err(format!(
                    "the model has no {kind} tensor '{name}' (it has: {})",
                    names.join(", ")
                ))
            })?;
            let shape = shape_of(o.dtype())
                .ok_or_else(|| err(format!("{kind} '{name}' is not a tensor")))?;
            let ok =
                shape.len() == 2 && (shape[0] == 1 || shape[0] == -1) && shape[1] == len as i64;
            if !ok {
                return Err(err(format!("{kind} tensor '{name}' has shape {shape:?}, the policy config expects [1, {len}]")));
            }
            Ok(())
        };
        for (n, l) in inputs {
            check("input", session.inputs(), n, *l)?;
        }
        for (n, l) in outputs {
            check("output", session.outputs(), n, *l)?;
        }
        if session.inputs().len() != inputs.len() {
            let names: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
            let ours: Vec<&str> = inputs.iter().map(|(n, _)| *n).collect();
            return Err(err(format!(
                "the model has {} inputs ({}); the policy config feeds {} ({})",
                names.len(),
                names.join(", "),
                ours.len(),
                ours.join(", ")
            )));
        }
        let ordered = session
            .inputs()
            .iter()
            .map(|o| {
                inputs
                    .iter()
                    .find(|(n, _)| *n == o.name())
                    .map(|(n, l)| (n.to_string(), *l))
                    .unwrap()
            })
            .collect();
        Ok(Self {
            session,
            file: file.to_path_buf(),
            inputs: ordered,
            outputs: outputs.iter().map(|(n, l)| (n.to_string(), *l)).collect(),
        })
    }

    /// A custom metadata value of the model.
    pub fn metadata(&self, key: &str) -> Option<String> {
        self.session.metadata().ok()?.custom(key)
    }

    /// Runs the network. `inputs` are given in the order passed to [`Self::load`] (by name);
    /// `outputs[i]` receives the i-th output passed to `load`.
    pub fn run(
        &mut self,
        inputs: &[(&str, &[f32])],
        outputs: &mut [&mut [f32]],
    ) -> Result<(), String> {
        let get = |name: &str| {
            inputs
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, v)| *v)
                .ok_or_else(|| format!("no value for input '{name}'"))
        };
        let tensor = |name: &str, len: usize| -> Result<TensorRef<'_, f32>, String> {
            let v = get(name)?;
            if v.len() != len {
                return Err(format!(
                    "input '{name}' has {} values, expected {len}",
                    v.len()
                ));
            }
            TensorRef::from_array_view(([1usize, len], v)).map_err(|e| e.to_string())
        };
        let result = match self.inputs.as_slice() {
            [(a, la)] => self.session.run(ort::inputs![tensor(a, *la)?]),
            [(a, la), (b, lb)] => self
                .session
                .run(ort::inputs![tensor(a, *la)?, tensor(b, *lb)?]),
            other => return Err(format!("{} inputs are not supported (1 or 2)", other.len())),
        };
        let out = result.map_err(|e| e.to_string())?;
        for ((name, len), dst) in self.outputs.iter().zip(outputs.iter_mut()) {
            let (_, data) = out[name.as_str()]
                .try_extract_tensor::<f32>()
                .map_err(|e| e.to_string())?;
            if data.len() != *len {
                return Err(format!(
                    "output '{name}' has {} values, expected {len}",
                    data.len()
                ));
            }
            dst.copy_from_slice(data);
        }
        Ok(())
    }
}

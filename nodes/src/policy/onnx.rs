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

/// A loaded policy network with one float input and one float output of known sizes.
pub struct OnnxPolicy {
    session: Session,
    pub file: PathBuf,
    input_len: usize,
    output: String,
    output_len: usize,
}

impl OnnxPolicy {
    /// Loads `file` and checks that tensor `input` is [1, input_len] (or [N, input_len] with a
    /// dynamic batch) and `output` is [1, output_len].
    pub fn load(
        file: &Path,
        input: &str,
        input_len: usize,
        output: &str,
        output_len: usize,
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
        check("input", session.inputs(), input, input_len)?;
        check("output", session.outputs(), output, output_len)?;
        if session.inputs().len() != 1 {
            let names: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
            return Err(err(format!(
                "the model has {} inputs ({}); this policy kind feeds exactly one, '{input}'",
                names.len(),
                names.join(", ")
            )));
        }
        Ok(Self {
            session,
            file: file.to_path_buf(),
            input_len,
            output: output.to_string(),
            output_len,
        })
    }

    /// A custom metadata value of the model.
    pub fn metadata(&self, key: &str) -> Option<String> {
        self.session.metadata().ok()?.custom(key)
    }

    /// Runs the network on `obs`, writing the action into `action`.
    pub fn run(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), String> {
        debug_assert_eq!(obs.len(), self.input_len);
        let input = TensorRef::from_array_view(([1usize, self.input_len], obs))
            .map_err(|e| e.to_string())?;
        let outputs = self
            .session
            .run(ort::inputs![input])
            .map_err(|e| e.to_string())?;
        let (_, data) = outputs[self.output.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| e.to_string())?;
        if data.len() != self.output_len {
            return Err(format!(
                "output has {} values, expected {}",
                data.len(),
                self.output_len
            ));
        }
        action.copy_from_slice(data);
        Ok(())
    }
}

//! The instruction a Flow node generates for, kept in a file beside the graph's other runtime
//! state, so that a respawned Flow (`$DAJI_RESTARTS` > 0) carries on with what the person asked
//! for instead of falling back to its default instruction.

use std::path::PathBuf;

pub struct InstructionKeeper {
    path: PathBuf,
}

impl InstructionKeeper {
    /// The keeper of node `node` of graph `graph` (a file in the temporary folder).
    pub fn new(graph: &str, node: &str) -> Self {
        Self {
            path: std::env::temp_dir().join(format!("daji-{graph}-{node}.instruction")),
        }
    }

    /// At start: the kept instruction if this is a restart; a first start forgets any left
    /// by an earlier run of the graph.
    pub fn resume(&self, restarts: u32) -> Option<(u64, String)> {
        if restarts == 0 {
            self.forget();
            return None;
        }
        let text = std::fs::read_to_string(&self.path).ok()?;
        let (id, text) = text.split_once('\n')?;
        Some((id.parse().ok()?, text.to_string()))
    }

    /// Keeps `id`/`text` (written to a new file, then renamed: never half a file).
    pub fn keep(&self, id: u64, text: &str) -> std::io::Result<()> {
        let tmp = self.path.with_extension("instruction.new");
        std::fs::write(&tmp, format!("{id}\n{text}"))?;
        std::fs::rename(&tmp, &self.path)
    }

    /// A clean stop: nothing to resume.
    pub fn forget(&self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_resumes_what_a_first_start_forgets() {
        let k = InstructionKeeper::new(&format!("resumetest{}", std::process::id()), "flow");
        k.keep(42, "walk in a circle\nslowly").unwrap();
        assert_eq!(
            k.resume(1),
            Some((42, "walk in a circle\nslowly".to_string()))
        );
        assert_eq!(k.resume(0), None, "a first start forgets");
        assert_eq!(k.resume(3), None, "and nothing is left to resume");
    }
}

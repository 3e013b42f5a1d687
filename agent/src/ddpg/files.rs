//! The networks' files (`actor.ot`, `critic.ot`, ...: libtorch archives of named tensors):
//! read with every failure said in one line, and loaded into a network only after each of
//! its variables was found in the file with its shape. libtorch's own errors carry a C++
//! backtrace and, for a shape that does not fit, a broadcasting message about "tensor a" and
//! "tensor b"; a user gets neither.

use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;
use tch::{nn, Tensor};

/// The first bytes of a libtorch archive (a zip file).
const ARCHIVE_MAGIC: [u8; 4] = *b"PK\x03\x04";

/// libtorch's message without the C++ backtrace it appends (from "Exception raised from" on,
/// and every "frame #N" line), so that no error reaches a user with one.
pub fn torch_message(text: &str) -> String {
    let cut = text.find("Exception raised from").unwrap_or(text.len());
    text[..cut]
        .lines()
        .filter(|line| !line.contains("frame #"))
        .collect::<Vec<_>>()
        .join("\n")
        .trim_end()
        .to_string()
}

/// The named tensors of network file `path`. A missing file, a file that is not a libtorch
/// archive and an archive libtorch cannot read each fail with a line that says so.
pub fn read_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    if path.is_dir() {
        bail!(
            "{} is a directory, not a network file (.ot)",
            path.display()
        );
    }
    let mut file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("no such file: {}", path.display())
        }
        Err(e) => bail!("cannot open {}: {e}", path.display()),
    };
    let mut magic = [0u8; 4];
    let whole = file.read_exact(&mut magic).is_ok();
    if !whole || magic != ARCHIVE_MAGIC {
        bail!(
            "{} is not a network checkpoint (ddpg-agent writes actor.ot, critic.ot, ... as \
             libtorch archives)",
            path.display()
        );
    }
    let named = Tensor::load_multi(path).map_err(|e| {
        anyhow::anyhow!(
            "{} is not a readable network checkpoint: {}",
            path.display(),
            torch_message(&e.to_string())
        )
    })?;
    Ok(named.into_iter().collect())
}

/// The shape of tensor `name` in network file `path`.
pub fn tensor_shape(path: &Path, name: &str) -> Result<Vec<i64>> {
    let named = read_tensors(path)?;
    named.get(name).map(Tensor::size).with_context(|| {
        format!(
            "{} holds no {name}: not a network ddpg-agent wrote",
            path.display()
        )
    })
}

/// Loads network file `path` into `vs`: every variable of `vs` must be in the file with its
/// shape, or nothing is loaded and the error names the first that is not.
pub fn load_into(vs: &mut nn::VarStore, path: &Path) -> Result<()> {
    let named = read_tensors(path)?;
    let mut variables: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    variables.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, var) in &variables {
        let Some(saved) = named.get(name) else {
            bail!(
                "{} holds no {name}: it is a network of another kind or configuration",
                path.display()
            );
        };
        if saved.size() != var.size() {
            bail!(
                "{}: {name} is {:?} in the file, {:?} in this configuration's network",
                path.display(),
                saved.size(),
                var.size()
            );
        }
    }
    tch::no_grad(|| -> Result<()> {
        for (name, var) in &mut variables {
            var.f_copy_(&named[name.as_str()]).map_err(|e| {
                anyhow::anyhow!(
                    "cannot load {name} from {}: {}",
                    path.display(),
                    torch_message(&e.to_string())
                )
            })?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backtrace_is_cut_from_libtorchs_messages() {
        let text = "Internal torch error: l1.weight: The size of tensor a (2) must match the size \
                    of tensor b (61)\nException raised from infer_size_impl at ../aten/src/ATen/\
                    ExpandUtils.cpp:35 (most recent call first):\nframe #0: c10::Error::Error(\
                    c10::SourceLocation) + 0x55 (0x7f in /usr/lib/libc10.so)\nframe #1: ...";
        let cut = torch_message(text);
        assert!(cut.ends_with("tensor b (61)"), "{cut}");
        assert!(!cut.contains("frame #") && !cut.contains("Exception raised"));
        assert_eq!(torch_message("plain"), "plain");
    }

    #[test]
    fn missing_files_non_archives_and_other_shapes_fail_in_a_line() {
        let dir = std::env::temp_dir().join(format!("net-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("none.ot");
        let err = read_tensors(&missing).unwrap_err().to_string();
        assert!(err.starts_with("no such file"), "{err}");
        let text = dir.join("text.ot");
        std::fs::write(&text, "hello").unwrap();
        let err = read_tensors(&text).unwrap_err().to_string();
        assert!(err.contains("not a network checkpoint"), "{err}");
        let zip = dir.join("zip.ot");
        std::fs::write(&zip, b"PK\x03\x04 but nothing else").unwrap();
        let err = format!("{:#}", read_tensors(&zip).unwrap_err());
        assert!(err.contains("not a readable network checkpoint"), "{err}");
        assert!(!err.contains("frame #"), "{err}");

        let saved = nn::VarStore::new(tch::Device::Cpu);
        let _ = nn::linear(saved.root() / "l1", 61, 20, Default::default());
        let path = dir.join("net.ot");
        saved.save(&path).unwrap();
        assert_eq!(tensor_shape(&path, "l1.weight").unwrap(), vec![20, 61]);
        let mut other = nn::VarStore::new(tch::Device::Cpu);
        let _ = nn::linear(other.root() / "l1", 2, 20, Default::default());
        let err = load_into(&mut other, &path).unwrap_err().to_string();
        assert!(err.contains("[20, 61] in the file, [20, 2]"), "{err}");
        let mut same = nn::VarStore::new(tch::Device::Cpu);
        let _ = nn::linear(same.root() / "l1", 61, 20, Default::default());
        load_into(&mut same, &path).unwrap();
        let (a, b) = (
            &saved.variables()["l1.weight"],
            &same.variables()["l1.weight"],
        );
        assert_eq!(Vec::<f32>::from(&a.view(-1)), Vec::<f32>::from(&b.view(-1)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! The `Header` section: the format version (hence the layout) and the model type.

use super::json::{kind, missing, number_value, Obj};
use super::layout::Layout;
use crate::bpx::invalid;
use crate::params::ParamError;
use serde_json::Value;

/// The header read: the section itself, the file's layout and a note on an old version.
pub(super) struct Header<'a> {
    pub obj: Obj<'a>,
    pub layout: Layout,
    pub notes: Vec<String>,
}

/// Reads and checks `Header`: its keys, the version and the model type.
pub(super) fn header<'a>(top: &Obj<'a>) -> Result<Header<'a>, ParamError> {
    let header = top.object("Header")?;
    header.keys(
        &["BPX", "Title", "Description", "References", "Model"],
        &|_| None,
    )?;
    let (major, minor) = version(&header)?;
    let layout = if major == 0 { Layout::V0 } else { Layout::V1 };
    let mut notes = Vec::new();
    if major == 0 && minor < 3 {
        notes.push(format!(
            "Header.BPX says 0.{minor}: read with the Butler-Volmer convention of BPX 0.3 and \
             later (j = 2 j0 sinh(F eta / 2RT)), as bpx and PyBaMM read it"
        ));
    }
    model(&header)?;
    Ok(Header {
        obj: header,
        layout,
        notes,
    })
}

/// The file's format version: (major, minor).
fn version(header: &Obj) -> Result<(u64, u64), ParamError> {
    let field = header.at("BPX");
    let text = match header.get("BPX") {
        None => return Err(missing(&field)),
        Some(Value::String(s)) => s.clone(),
        // A float is deprecated but accepted, as `bpx` accepts it: 0.4 is "0.4".
        Some(v @ Value::Number(_)) => {
            let x = number_value(v, &field)?;
            if !(0.0..1e6).contains(&x) {
                return Err(invalid(&field, format!("is not a BPX version: {x}")));
            }
            format!("{x:.1}")
        }
        Some(other) => {
            return Err(invalid(
                &field,
                format!("expected a version string, got {}", kind(other)),
            ))
        }
    };
    let parts: Vec<&str> = text.split('.').collect();
    let parsed: Option<Vec<u64>> = if (2..=3).contains(&parts.len()) {
        parts
            .iter()
            .map(|p| {
                (!p.is_empty() && p.len() <= 6 && p.bytes().all(|b| b.is_ascii_digit()))
                    .then(|| p.parse().ok())
                    .flatten()
            })
            .collect()
    } else {
        None
    };
    let Some(parsed) = parsed else {
        return Err(invalid(
            &field,
            format!(
                "`{}` is not a version of the form X.Y or X.Y.Z",
                crate::quote::quote(&text)
            ),
        ));
    };
    let (major, minor) = (parsed[0], parsed[1]);
    if major == 0 || (major == 1 && minor <= 1) {
        Ok((major, minor))
    } else {
        Err(invalid(
            &field,
            format!("BPX {text} is newer than battery-sim reads (0.x to 1.1.x)"),
        ))
    }
}

/// Refuses a model type other than `SPMe` and `DFN`, saying why.
fn model(header: &Obj) -> Result<(), ParamError> {
    match header.opt_string("Model")? {
        None => Err(missing(&header.at("Model"))),
        Some("SPMe" | "DFN") => Ok(()),
        Some("SPM") => Err(invalid(
            &header.at("Model"),
            "an SPM parameterisation has no Electrolyte and no Separator, which \
             battery-sim's SPMeT needs: give an SPMe or DFN file",
        )),
        Some("Partial") => Err(invalid(
            &header.at("Model"),
            "a Partial parameterisation does not describe a whole cell: give an SPMe or DFN file",
        )),
        Some(other) => Err(invalid(
            &header.at("Model"),
            format!(
                "unknown model `{}`; BPX models are SPM, SPMe, DFN and Partial",
                crate::quote::quote(other)
            ),
        )),
    }
}

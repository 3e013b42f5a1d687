//! The paper's study: its plan and queue of trials, the study directory's runs, the report
//! drawn from them, and the scenarios of the limits that bind.

pub mod plan;
pub mod report;
pub mod runs;
pub mod scenarios;

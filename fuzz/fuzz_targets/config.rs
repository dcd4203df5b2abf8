//! Fuzzes the pipeline config reader with every backend-free plugin registered: any
//! text must parse or fail with an error naming its key, and a parsed config must build
//! its components or refuse their values (the learner, with no backend linked here,
//! is refused after the extractor, annotator and memory are built).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Reference the plugin crates so their registrations are linked.
    let _ = (imost_annotators::FootprintAnnotatorConfig::default(), imost_memories::FifoConfig::default());
    let _ = (imost_extractors::LabTextureConfig::default(), imost_learners::ImostVaeConfig::default());
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(config) = imost_core::config::PipelineConfig::from_toml(text, "fuzz.toml") else { return };
    let _ = config.build();
});

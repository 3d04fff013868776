//! `frsba-plant-sim`: see `frsba_pipeline::services::plant_sim`.

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("plant-sim", frsba_pipeline::services::plant_sim)
}

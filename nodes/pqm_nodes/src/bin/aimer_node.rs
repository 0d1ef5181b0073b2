//! The `aimer_node` node: see `pqm_nodes::aimer_node` (`aimer_node --help` lists its parameters and topics).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pqm_nodes::runtime::node::main(&pqm_nodes::aimer_node::spec(), pqm_nodes::aimer_node::run)
}

"""Networks: the conditional motion prediction (CMP) network and its building blocks."""

def interpretation(table, flow, early_df) -> str:
    return ""

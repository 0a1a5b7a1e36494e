"""The granular column collapse, engine-neutral: geometry, deposit measures, outputs, published experiments."""

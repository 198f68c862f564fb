"""Map context per agent: lane matching, routes along the lane graph, crosswalks ahead."""

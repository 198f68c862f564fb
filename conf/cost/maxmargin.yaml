name: maxmargin

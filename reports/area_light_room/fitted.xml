<?xml version="1.0" encoding="utf-8"?>
<!-- area_light_room.xml with fitted materials replaced by phongval_phong (classic): plastic, walls -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="8" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="70" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 1, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.19612629308671065, 0.19579679848124643, 0.1945968469845932" />
            <rgb name="k_s" value="0.0036161453429814834, 0.005200285413905494, 0.00996558006720413" />
            <float name="n" value="7.052224289855334" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.07216535530645483, 0.0963778036916369, 0.16900555705539275" />
        <rgb name="k_s" value="0.12386267483071162, 0.1282267433900357, 0.14150498974928974" />
        <float name="n" value="12.713909097931559" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.8, 0" />
        <float name="radius" value="0.8" />
        <ref id="plastic" />
    </shape>
    <shape type="rectangle" id="ceiling_light">
        <transform name="to_world">
            <rotate x="1" angle="90" />
            <scale value="0.5" />
            <translate y="3.95" />
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="15, 15, 15" />
        </emitter>
    </shape>
</scene>
